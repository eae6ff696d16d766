"""The UR3 CobotOps log (a real robot's joint currents with protective-stop and grip-lost
labels): where to find the published file, and reading it as published into a data set."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from predictors.datasets.container import CurrentDataset
from predictors.datasets.log_table import file_sha256, table_to_dataset
from predictors.datasets.windows import DEFAULT_GAP_FACTOR

UR3_FILENAME = "dataset_02052023.csv"
UR3_SHA256 = "63f170f2c6187b94afd2191b064fb0645448ab9c28c624edebfc11a215795388"
UR3_ENV_VAR = "SCARA_PDM_UR3_PATH"
UR3_CREDIT = (
    "M. Tyrovolas, K. Aliev, D. Antonelli, C. Stylios, UR3 CobotOps, UCI Machine Learning "
    "Repository, 2024, doi:10.24432/C5J891, CC BY 4.0"
)
UR3_CHANNELS: tuple[str, ...] = tuple(f"Current_J{i}" for i in range(6))
#: The UR3 file's label columns and the label names each gives (False -> 0, True -> 1).
UR3_LABELS: dict[str, tuple[str, str]] = {
    "Robot_ProtectiveStop": ("normal", "protective_stop"),
    "grip_lost": ("normal", "grip_lost"),
}
_REPO_ROOT = Path(__file__).resolve().parents[2]


def find_ur3_file() -> Path:
    """Locate the UR3 CobotOps CSV: ``$SCARA_PDM_UR3_PATH`` (a file or its folder), then
    ``../shared/data/ur3_cobotops/`` next to the repository root and the working directory."""
    candidates: list[Path] = []
    env = os.environ.get(UR3_ENV_VAR)
    if env:
        p = Path(env).expanduser()
        candidates.append(p / UR3_FILENAME if p.is_dir() else p)
    rel = Path("..") / "shared" / "data" / "ur3_cobotops" / UR3_FILENAME
    for root in (_REPO_ROOT, Path.cwd()):
        cand = (root / rel).resolve()
        if cand not in candidates:
            candidates.append(cand)
    for cand in candidates:
        if cand.is_file():
            return cand
    looked = "\n  ".join(str(c) for c in candidates)
    raise FileNotFoundError(
        f"UR3 CobotOps file {UR3_FILENAME} not found; looked in:\n  {looked}\n"
        f"Set {UR3_ENV_VAR} to the file or its folder."
    )


def load_ur3_cobotops(
    path: str | os.PathLike | None = None,
    label: str = "Robot_ProtectiveStop",
    *,
    gap_factor: float = DEFAULT_GAP_FACTOR,
    test_fraction: float = 0.2,
) -> CurrentDataset:
    """The UR3 CobotOps log as a data set: Current_J0..J5 [A] at about 1 Hz, labelled by ``label``.

    ``label`` is ``"Robot_ProtectiveStop"`` (labels normal / protective_stop) or
    ``"grip_lost"`` (normal / grip_lost). The file is read as published (``;`` separator,
    ``,`` decimal mark, empty trailing columns); its 54 rows with empty fields are dropped
    and reported. A step longer than ``gap_factor`` times the median step (1.005 s) starts
    a new segment: the 5.2 h pause between sessions and the 9 s and 31 s pauses. The last
    ``test_fraction`` of the log (in time) is the test split.
    """
    import pandas as pd

    if label not in UR3_LABELS:
        raise ValueError(f"label must be one of {sorted(UR3_LABELS)}, got {label!r}")
    path = find_ur3_file() if path is None else Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"UR3 CobotOps file not found at {path}")
    digest = file_sha256(path)
    if digest != UR3_SHA256:
        warnings.warn(
            f"{path} has sha256 {digest}, not the published {UR3_SHA256}; results may differ",
            stacklevel=2,
        )
    try:
        df = pd.read_csv(path, sep=";", decimal=",")
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise ValueError(f"cannot read {path} as the UR3 CobotOps CSV: {err}") from err
    df = df.loc[:, [not str(c).startswith("Unnamed:") for c in df.columns]]
    df.columns = [str(c).strip() for c in df.columns]
    needed = [*UR3_CHANNELS, "Timestamp", label]
    missing = [c for c in needed if c not in df.columns]
    if missing:
        raise ValueError(f"{path} lacks the UR3 CobotOps columns {missing}")
    flags = df[label].map(_parse_bool)
    if flags.isna().sum() > df[label].isna().sum():
        raise ValueError(f"column {label!r} of {path} holds values other than True/False")
    df = df.assign(**{label: flags})
    meta = {
        "source": "UR3 CobotOps (real robot log)",
        "path": str(path),
        "sha256": digest,
        "sha256_matches_published": digest == UR3_SHA256,
        "credit": UR3_CREDIT,
        "licence": "CC BY 4.0",
        "label_column": label,
    }
    return table_to_dataset(
        df,
        source=path,
        meta=meta,
        label_column=label,
        time_column="Timestamp",
        channels=UR3_CHANNELS,
        sample_rate_hz=None,
        label_names=UR3_LABELS[label],
        segment_column=None,
        gap_factor=gap_factor,
        test_fraction=test_fraction,
        split_by="log",
    )


def _parse_bool(value: object) -> float:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return np.nan
    if isinstance(value, (bool, np.bool_)):
        return float(value)
    text = str(value).strip().lower()
    if text in ("true", "1", "1.0"):
        return 1.0
    if text in ("false", "0", "0.0"):
        return 0.0
    return np.nan
