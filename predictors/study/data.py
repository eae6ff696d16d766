"""The study's data: the simulator's study protocol, the UR3 CobotOps log or a file, and
their provenance for the results (with the UR3 log's credit line)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from predictors.datasets import (
    CurrentDataset,
    load_current_log,
    load_ur3_cobotops,
    record_study_dataset,
)
from predictors.datasets.container import FORMAT_TAG

#: Data set credit required wherever results on the UR3 log appear.
UR3_CREDIT_LINE = (
    "UR3 CobotOps, Tyrovolas et al., UCI ML Repository 2024, doi:10.24432/C5J891, CC BY 4.0"
)


def load_data(
    data: str | os.PathLike | CurrentDataset,
    *,
    seed: int = 0,
    samples_per_state: int = 10_000,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
    log_options: dict[str, Any] | None = None,
) -> CurrentDataset:
    """``"study"`` records the study protocol from the simulator (cached as
    ``cache_dir/dataset.npz`` when given), ``"ur3"`` loads the UR3 CobotOps log, anything else
    is a log file (CSV, Parquet, NPZ) read with ``log_options`` (the keyword arguments of
    :func:`~predictors.datasets.load_current_log`: label, time, segment and group columns,
    channels, sample rate, separator, decimal mark) or a saved data set."""
    options = {k: v for k, v in (log_options or {}).items() if v is not None}
    if isinstance(data, CurrentDataset):
        _no_log_options(options, "a data set object")
        return data
    text = os.fspath(data)
    if text in ("ur3", "study"):
        _no_log_options(options, f"--data {text}")
    if text == "ur3":
        return load_ur3_cobotops()
    if text == "study":
        cache = Path(cache_dir) / "dataset.npz" if cache_dir is not None else None
        if cache is not None and cache.is_file():
            ds = CurrentDataset.load(cache)
            meta = ds.meta
            if meta.get("seed") == seed and meta.get("samples_per_state") == samples_per_state:
                return ds
        ds = record_study_dataset(seed=seed, samples_per_state=samples_per_state, progress=progress)
        if cache is not None:
            ds.save(cache)
        return ds
    if options and _is_saved_dataset(Path(text)):
        ds = CurrentDataset.load(text)
        saved = (ds.meta.get("columns") or {}).get("group_column")
        if options.get("group_column") not in (None, saved):
            raise ValueError(
                f"--group-column {options['group_column']!r}: the saved data set {text} was "
                f"grouped by {saved!r} when it was made; convert the log again with "
                "scara-pdm dataset --from-log ... --group-column, or give the log itself"
            )
        _no_log_options({k: v for k, v in options.items() if k != "group_column"}, text)
        return ds
    return load_current_log(text, **options)


def _is_saved_dataset(path: Path) -> bool:
    """Whether ``path`` is a data set written by :meth:`CurrentDataset.save`."""
    import zipfile

    import numpy as np

    if not (path.suffix.lower() == ".npz" and zipfile.is_zipfile(path)):
        return False
    with np.load(path, allow_pickle=False) as npz:
        return "format" in npz.files and str(npz["format"]) == FORMAT_TAG


def _no_log_options(options: dict[str, Any], what: str) -> None:
    """Refuse log column options where there is no log to read them from."""
    if options:
        flags = ", ".join("--" + k.replace("_", "-") for k in sorted(options))
        raise ValueError(
            f"{flags} apply to a log file (.csv, .tsv, .parquet, .npz of columns), not to {what}"
        )


def describe_data(ds: CurrentDataset) -> dict[str, Any]:
    """Provenance of a data set for results.json (sizes, rates, names, source, credit)."""
    meta = ds.meta or {}
    out = {
        "source": meta.get("source"),
        "n_samples": len(ds),
        "n_train": int((ds.split == 0).sum()),
        "n_test": int((ds.split == 1).sum()),
        "sample_rate_hz": ds.sample_rate_hz,
        "channel_names": list(ds.channel_names),
        "label_names": list(ds.label_names),
        "n_segments": ds.n_segments,
        "labelled": ds.y is not None,
        "n_groups": len(ds.group_names) if ds.group is not None else ds.n_segments,
        "group_column": (meta.get("columns") or {}).get("group_column"),
        "split_rule": meta.get("split_rule"),
    }
    for key in (
        "seed",
        "samples_per_state",
        "filter",
        "env_config",
        "path",
        "sha256",
        "dropped_rows",
        "label_column",
    ):
        if key in meta:
            out[key] = meta[key]
    if is_ur3(ds):
        out["credit"] = UR3_CREDIT_LINE
    return out


def is_ur3(ds: CurrentDataset) -> bool:
    """Whether the data set is the UR3 CobotOps log (its results carry the credit line)."""
    meta = ds.meta or {}
    text = " ".join(str(meta.get(k, "")) for k in ("source", "credit", "path")).lower()
    return "ur3" in text or "cobotops" in text
