"""Loaders for measured current logs: the UR3 CobotOps file and a user's own CSV / NPZ / Parquet.

Both go through one table-to-dataset path: rows with an empty or non-finite field in a used
column are dropped and counted (warning and ``meta["dropped_rows"]``), a pause in time longer
than ``gap_factor`` median steps starts a new segment, and the split is chronological.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import warnings
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from predictors.datasets.container import (
    FORMAT_TAG,
    CurrentDataset,
    chronological_split,
    package_version,
    run_ids,
)
from predictors.datasets.windows import DEFAULT_GAP_FACTOR, segments_from_gaps

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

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
#: At most this many dropped row numbers are listed in ``meta["dropped_row_indices"]``.
_MAX_LISTED_ROWS = 1000
_REPO_ROOT = Path(__file__).resolve().parents[2]


class DroppedRowsWarning(UserWarning):
    """Rows of a log were dropped because a used field was empty or not finite."""


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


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
    digest = _sha256(path)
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
    return _table_to_dataset(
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


# --------------------------------------------------------------------------------------
def load_current_log(
    path: str | os.PathLike,
    label_column: str | None = None,
    time_column: str | None = None,
    channels: Sequence[str] | None = None,
    sample_rate_hz: float | None = None,
    label_names: Sequence[str] | None = None,
    *,
    segment_column: str | None = None,
    gap_factor: float = DEFAULT_GAP_FACTOR,
    test_fraction: float = 0.2,
    split_by: Literal["log", "segment", "label"] = "log",
    sep: str | None = None,
    decimal: str = ".",
) -> CurrentDataset:
    """A user's own current log (``.csv``, ``.tsv``, ``.parquet`` or ``.npz``) as a data set.

    - ``channels``: the current columns (default: every column of numbers that is not the
      label, time or segment column and not entirely empty; columns of text are left out
      with a warning, and without ``time_column`` a column named like a time axis,
      :data:`TIME_LIKE`, is an error rather than a current). A cell of a current or time
      column that is not a number is an error naming the column, the row and the text;
      numbers stored as text (a Parquet string column) are converted.
    - ``label_column``: labels as names (strings, booleans) or integer indices; with
      ``label_names`` given, a name outside it or an index out of range is an error;
      without, the sorted distinct values become the names. None: an unlabelled log.
    - ``time_column``: seconds, or date-times (ISO 8601); without it ``sample_rate_hz`` is
      required and rows are taken as evenly spaced.
    - ``segment_column``: ids of separate recordings; segments also break at time gaps.
    - ``split_by``: the chronological split is taken over the whole log, within each
      segment, or within each label.

    An ``.npz`` holds one 1-D array per column (a 2-D ``x`` with ``channel_names`` is
    expanded into columns); an ``.npz`` saved by :meth:`CurrentDataset.save` is loaded as it is.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no log file at {path}")
    df = _read_table(path, sep=sep, decimal=decimal)
    if isinstance(df, CurrentDataset):
        return df
    meta = {"source": "user log", "path": str(path), "sha256": _sha256(path)}
    if label_names is not None:
        label_names = tuple(str(n) for n in label_names)
        if not label_names or len(set(label_names)) != len(label_names):
            raise ValueError(f"label_names must be distinct and non-empty, got {label_names!r}")
    return _table_to_dataset(
        df,
        source=path,
        meta=meta,
        label_column=label_column,
        time_column=time_column,
        channels=channels,
        sample_rate_hz=sample_rate_hz,
        label_names=label_names,
        segment_column=segment_column,
        gap_factor=gap_factor,
        test_fraction=test_fraction,
        split_by=split_by,
    )


def _read_table(path: Path, *, sep: str | None, decimal: str) -> pd.DataFrame | CurrentDataset:
    import pandas as pd

    name = path.name.lower()
    if name.endswith(".npz"):
        return _read_npz(path)
    try:
        if name.endswith((".csv", ".csv.gz", ".csv.zip", ".csv.bz2", ".csv.xz")):
            if sep is None:
                return pd.read_csv(path, sep=None, engine="python", decimal=decimal)
            return pd.read_csv(path, sep=sep, decimal=decimal)
        if name.endswith((".tsv", ".tsv.gz")):
            return pd.read_csv(path, sep="\t" if sep is None else sep, decimal=decimal)
        if name.endswith((".parquet", ".pq")):
            return pd.read_parquet(path)
    except (ValueError, OSError, UnicodeDecodeError, pd.errors.ParserError) as err:
        raise ValueError(f"cannot read {path}: {err}") from err
    except Exception as err:  # pyarrow and zip errors that are not ValueError/OSError
        raise ValueError(f"cannot read {path}: {type(err).__name__}: {err}") from err
    raise ValueError(
        f"unknown log format {path.suffix!r} for {path}: expected .csv, .tsv, .parquet or .npz"
    )


def _read_npz(path: Path) -> pd.DataFrame | CurrentDataset:
    import pandas as pd

    if not zipfile.is_zipfile(path):
        raise ValueError(f"cannot read {path}: not an .npz (zip) archive")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except ValueError as err:
        raise ValueError(f"{path} holds pickled objects, which are not loaded: {err}") from err
    except Exception as err:  # not a zip, or a damaged one
        raise ValueError(f"cannot read {path} as .npz: {type(err).__name__}: {err}") from err
    tag = arrays.get("format")
    if tag is not None and tag.shape == () and str(tag) == FORMAT_TAG:
        return CurrentDataset.load(path)
    columns: dict[str, np.ndarray] = {}
    x = arrays.pop("x", None)
    names = arrays.pop("channel_names", None)
    if x is not None:
        if x.ndim != 2:
            raise ValueError(f"array 'x' in {path} must have shape (T, C), got {x.shape}")
        if names is not None and names.shape != (x.shape[1],):
            raise ValueError(
                f"'channel_names' in {path} must have one name per column of x ({x.shape[1]}), "
                f"got shape {names.shape}"
            )
        col_names = (
            [str(n) for n in names] if names is not None else [f"x{i}" for i in range(x.shape[1])]
        )
        columns.update({n: x[:, i] for i, n in enumerate(col_names)})
    lengths = {key: arr.shape[0] for key, arr in arrays.items() if arr.ndim == 1}
    n_rows = x.shape[0] if x is not None else (max(lengths.values()) if lengths else 0)
    for key, arr in arrays.items():
        if arr.ndim == 1 and arr.shape[0] == n_rows and key not in columns:
            columns[key] = arr
    if not columns or n_rows == 0:
        raise ValueError(f"{path} holds no column arrays (1-D arrays of equal length, or x (T, C))")
    return pd.DataFrame(columns)


def _resolve(df: pd.DataFrame, name: str, what: str) -> str:
    if name in df.columns:
        return name
    stripped = [c for c in df.columns if str(c).strip() == str(name).strip()]
    if len(stripped) == 1:
        return stripped[0]
    shown = ", ".join(repr(str(c)) for c in list(df.columns)[:40])
    raise ValueError(f"{what} {name!r} is not a column of the log; columns are: {shown}")


def _row_name(source: Path, position: int) -> str:
    """Row ``position`` (0-based, of the table) as a user counts it in ``source``: in a CSV the
    header is row 1, in other formats the first row of data is."""
    name = source.name.lower()
    if ".csv" in name or ".tsv" in name:
        return f"row {position + 2} of {source.name} (the header is row 1)"
    return f"row {position + 1} of {source.name}"


def _is_text(series: pd.Series) -> bool:
    import pandas as pd

    return series.dtype == object or pd.api.types.is_string_dtype(series.dtype)


def _cell_number(value: object) -> float | None:
    """A cell as a number: NaN for an empty one, None for one that is not a number."""
    if isinstance(value, str):
        text = value.strip()
        if not text:
            return np.nan
        try:
            return float(text)
        except ValueError:
            return None
    if value is None or value is np.nan:
        return np.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        import pandas as pd

        return np.nan if pd.isna(value) is True else None


def _text_numbers(series: pd.Series) -> tuple[np.ndarray, list[int]]:
    """A text column's cells as numbers (empty cells NaN) and the positions of the cells that
    are not numbers."""
    cells = [_cell_number(v) for v in series.to_numpy(dtype=object)]
    bad = [i for i, v in enumerate(cells) if v is None]
    values = np.array([np.nan if v is None else v for v in cells], dtype=np.float64)
    return values, bad


def _not_a_number(
    series: pd.Series,
    column: str,
    source: Path,
    position: int,
    role: str = "column",
    rule: str = "must be numeric",
) -> ValueError:
    """The error for the cell at ``position``: the column, its ``rule``, the row and the text."""
    text = str(series.iloc[position])
    hint = ""
    if "," in text and _cell_number(text.replace(",", ".")) is not None:
        hint = " (a decimal comma? give decimal=',' / --decimal ,)"
    where = _row_name(source, position)
    return ValueError(f"{role} {column!r} {rule}: {where} holds {text!r}{hint}")


def _numeric(series: pd.Series, column: str, source: Path) -> np.ndarray:
    """A used column as float64 (empty cells NaN); a cell that is not a number is an error
    naming the column, its row and its text. Text that all reads as numbers is converted."""
    import pandas as pd

    if series.dtype == bool:
        return series.to_numpy(dtype=np.float64)
    if pd.api.types.is_numeric_dtype(series.dtype):
        return series.to_numpy(dtype=np.float64, na_value=np.nan)
    if _is_text(series):
        values, bad = _text_numbers(series)
        if bad:
            raise _not_a_number(series, column, source, bad[0])
        return values
    try:
        values = pd.to_numeric(series, errors="raise")
    except (ValueError, TypeError) as err:
        raise ValueError(f"column {column!r} must be numeric: {err}") from err
    return np.asarray(values, dtype=np.float64)


#: Column names that read as a time axis (case and surrounding spaces ignored, an optional
#: unit such as ``_s``, `` [s]`` or `` (ms)``): without ``time_column`` such a column is not
#: taken for a current channel.
TIME_LIKE = re.compile(r"^(t|time|times|timestamp|datetime)(_?(s|ms|us|ns)|\s*[\[(][^\])]*[\])])?$")


def _auto_channels(df: pd.DataFrame, used: dict[str, str], source: Path) -> list[str]:
    """The current columns when none are named: every column with numbers that is not the
    label, time or segment column. Text columns without a single number are left out (with a
    warning); a column of numbers with a cell of text is an error naming the cell; without a
    time column, one named like a time axis (:data:`TIME_LIKE`) must be named as one or left
    out by naming the channels."""
    import pandas as pd

    chosen, text_columns = [], []
    for c in df.columns:
        series = df[c]
        if c in used.values() or series.dtype == bool or series.isna().all():
            continue
        if _is_text(series):
            values, bad = _text_numbers(series)
            if np.isnan(values).all():
                text_columns.append(str(c))
                continue
            if bad:
                raise _not_a_number(series, str(c), source, bad[0])
        elif not pd.api.types.is_numeric_dtype(series.dtype):
            continue
        if "time_column" not in used and TIME_LIKE.match(str(c).strip().lower()):
            raise ValueError(
                f"column {str(c)!r} of {source.name} looks like a time column, not a current: "
                "give it as the time column (time_column=, --time-column) or name the current "
                "columns (channels=, --channels)"
            )
        chosen.append(c)
    if text_columns:
        warnings.warn(
            f"{source.name}: columns {text_columns} hold text, not numbers: not read as "
            "current channels",
            stacklevel=4,
        )
    return chosen


_TIME_RULE = "must hold seconds or ISO 8601 date-times"


def _time_seconds(series: pd.Series, column: str, source: Path) -> tuple[np.ndarray, str | None]:
    import pandas as pd

    if pd.api.types.is_numeric_dtype(series) and series.dtype != bool:
        return series.to_numpy(dtype=np.float64, na_value=np.nan), None
    if _is_text(series):
        values, bad = _text_numbers(series)
        if not bad:
            return values, None
        if len(bad) < int(series.notna().sum()):  # numbers with some text among them
            raise _not_a_number(series, column, source, bad[0], "time column", _TIME_RULE)
    stamps = pd.to_datetime(series, utc=True, format="ISO8601", errors="coerce")
    blank = series.map(lambda v: isinstance(v, str) and not v.strip()).to_numpy(dtype=bool)
    wrong = np.flatnonzero(stamps.isna().to_numpy() & series.notna().to_numpy() & ~blank)
    if wrong.size:
        raise _not_a_number(series, column, source, int(wrong[0]), "time column", _TIME_RULE)
    valid = stamps.dropna()
    if valid.empty:
        return np.full(len(series), np.nan), None
    t0 = valid.iloc[0]
    seconds = (stamps - t0).dt.total_seconds().to_numpy(dtype=np.float64, na_value=np.nan)
    return seconds, t0.isoformat()


def _labels(
    series: pd.Series, column: str, label_names: tuple[str, ...] | None
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Label indices and names for the kept (non-missing) values of ``series``."""
    import pandas as pd

    values = series.to_numpy()
    integer = pd.api.types.is_integer_dtype(series) or (
        pd.api.types.is_float_dtype(series) and np.all(np.mod(values.astype(float), 1) == 0)
    )
    if integer and series.dtype != bool:
        ints = values.astype(np.int64)
        if label_names is None:
            uniq = np.unique(ints)
            return np.searchsorted(uniq, ints).astype(np.int64), tuple(str(u) for u in uniq)
        bad = (ints < 0) | (ints >= len(label_names))
        if bad.any():
            raise ValueError(
                f"label column {column!r} holds index {int(ints[bad][0])}, outside "
                f"0..{len(label_names) - 1} (label_names {list(label_names)})"
            )
        return ints, label_names
    text = np.array([str(v) for v in values], dtype=object)
    if label_names is None:
        label_names = tuple(sorted(set(text.tolist())))
    lookup = {name: i for i, name in enumerate(label_names)}
    unknown = sorted({v for v in text.tolist() if v not in lookup})
    if unknown:
        raise ValueError(
            f"label column {column!r} holds unknown label names {unknown[:10]}; "
            f"label_names are {list(label_names)}"
        )
    return np.array([lookup[v] for v in text], dtype=np.int64), label_names


def _table_to_dataset(
    df: pd.DataFrame,
    *,
    source: Path,
    meta: dict,
    label_column: str | None,
    time_column: str | None,
    channels: Sequence[str] | None,
    sample_rate_hz: float | None,
    label_names: tuple[str, ...] | None,
    segment_column: str | None,
    gap_factor: float,
    test_fraction: float,
    split_by: str,
) -> CurrentDataset:
    if split_by not in ("log", "segment", "label"):
        raise ValueError(f"split_by must be 'log', 'segment' or 'label', got {split_by!r}")
    if split_by == "label" and label_column is None:
        raise ValueError("split_by='label' needs a label_column")
    chronological_split(np.zeros(1), test_fraction)  # validates test_fraction early
    if sample_rate_hz is not None and not (
        isinstance(sample_rate_hz, (int, float))
        and np.isfinite(sample_rate_hz)
        and sample_rate_hz > 0
    ):
        raise ValueError(f"sample_rate_hz must be a positive number [Hz], got {sample_rate_hz!r}")
    if time_column is None and sample_rate_hz is None:
        raise ValueError("sample_rate_hz is required when time_column is not given")
    if len(df) == 0:
        raise ValueError(f"{source} has no rows")

    used = {}
    for role, name in (
        ("label_column", label_column),
        ("time_column", time_column),
        ("segment_column", segment_column),
    ):
        if name is not None:
            used[role] = _resolve(df, name, role)
    if channels is None:
        chan_cols = _auto_channels(df, used, source)
        if not chan_cols:
            raise ValueError(f"{source} has no numeric current columns; name them with channels=")
    else:
        if isinstance(channels, str):
            channels = [channels]
        chan_cols = [_resolve(df, c, "channel") for c in channels]
        if not chan_cols:
            raise ValueError("channels must name at least one column")
        if len(set(chan_cols)) != len(chan_cols):
            raise ValueError(f"channels must be distinct, got {list(channels)}")
        overlap = set(chan_cols) & set(used.values())
        if overlap:
            raise ValueError(f"columns {sorted(overlap)} cannot be both a channel and a label/time")

    x = np.column_stack([_numeric(df[c], str(c), source) for c in chan_cols])
    bad = ~np.isfinite(x).all(axis=1)
    t0_iso = None
    if "time_column" in used:
        t_all, t0_iso = _time_seconds(df[used["time_column"]], used["time_column"], source)
        bad |= ~np.isfinite(t_all)
    if "label_column" in used:
        bad |= df[used["label_column"]].isna().to_numpy()
    if "segment_column" in used:
        seg_col = df[used["segment_column"]]
        bad |= seg_col.isna().to_numpy()
    n_bad = int(bad.sum())
    keep = ~bad
    if not keep.any():
        raise ValueError(f"every row of {source} has an empty or non-finite field in a used column")
    rows = np.flatnonzero(keep)
    if n_bad:
        msg = (
            f"{source.name}: dropped {n_bad} of {len(df)} rows with empty or non-finite "
            f"fields in {[*chan_cols, *used.values()]}"
        )
        warnings.warn(msg, DroppedRowsWarning, stacklevel=3)
        log.info(msg)

    x = x[keep]
    y, names = (None, ())
    if "label_column" in used:
        y, names = _labels(df[used["label_column"]][keep], used["label_column"], label_names)
    elif label_names is not None:
        raise ValueError("label_names given without a label_column")

    if "time_column" in used:
        t = t_all[keep]
        dt = np.diff(t)
        if np.any(dt <= 0):
            row = int(rows[int(np.argmax(dt <= 0)) + 1])
            raise ValueError(
                f"time column {used['time_column']!r} must be strictly increasing; "
                f"{_row_name(source, row)} is not later than the row before it"
            )
        segment = segments_from_gaps(t, gap_factor)
    else:
        t = rows.astype(np.float64) / float(sample_rate_hz)
        segment = np.zeros(len(rows), dtype=np.int64)
    if "segment_column" in used:
        segment = run_ids(segment, seg_col.to_numpy()[keep])
    else:
        segment = run_ids(segment)
    if sample_rate_hz is None:
        same = segment[1:] == segment[:-1]
        steps = np.diff(t)[same]
        if steps.size == 0:
            raise ValueError("sample_rate_hz cannot be estimated from fewer than two samples")
        sample_rate_hz = 1.0 / float(np.median(steps))

    groups = {"log": np.zeros(len(rows), dtype=np.int64), "segment": segment, "label": y}[split_by]
    split = chronological_split(groups, test_fraction)
    gaps = [
        {"after_row": int(rows[i]), "dt_s": float(t[i + 1] - t[i])}
        for i in np.flatnonzero(segment[1:] != segment[:-1])
    ]
    meta = {
        **meta,
        "package_version": package_version(),
        "columns": {
            "channels": [str(c) for c in chan_cols],
            **{k: str(v) for k, v in used.items()},
        },
        "rows_in_file": int(len(df)),
        "rows_kept": int(len(rows)),
        "dropped_rows": n_bad,
        "dropped_row_indices": np.flatnonzero(bad)[:_MAX_LISTED_ROWS].tolist(),
        "time_origin_utc": t0_iso,
        "gap_rule": f"dt > {gap_factor:g} x median step starts a new segment",
        "segment_breaks": gaps,
        "test_fraction": test_fraction,
        "split_rule": f"chronological, last {test_fraction:g} of each {split_by} is test",
    }
    return CurrentDataset(
        x=x.astype(np.float32),
        y=y,
        t=t,
        segment=segment,
        split=split,
        channel_names=tuple(str(c) for c in chan_cols),
        label_names=names,
        sample_rate_hz=float(sample_rate_hz),
        meta=meta,
    )
