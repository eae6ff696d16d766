"""``CurrentDataset``: labelled current samples with their time base, segments and split.

One object serves the simulator's study protocol, the UR3 CobotOps log and a user's own log,
so that windows, models and reports never need to know where the currents came from. It is
saved as a single ``.npz`` that loads without pickle.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from predictors.datasets.atomic import atomic_write

#: The tag stored in every saved data set; a file without it is refused.
FORMAT_TAG = "scara-pdm/current-dataset"
#: The layout version of saved files this code reads and writes.
FORMAT_VERSION = 1
#: At most this many group names are listed in a summary.
_MAX_SHOWN_GROUPS = 20

TRAIN: int = 0
TEST: int = 1
#: The split codes a data set may hold, and their names.
SPLIT_NAMES: dict[int, str] = {TRAIN: "train", TEST: "test"}
#: ``meta`` key naming the groups of the training part that validate (early stopping, BO).
VALIDATION_GROUPS_KEY = "validation_groups"
#: ``meta`` key listing every rotation of the validation groups (the first is
#: ``validation_groups``): BO scores a trial on each, seed-ensemble members take them in turn.
VALIDATION_ROTATIONS_KEY = "validation_rotations"


def package_version() -> str:
    """The installed scara-pdm version, or ``"0+unknown"`` when running from an uninstalled tree."""
    try:
        return importlib.metadata.version("scara-pdm")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def json_safe(value: object) -> object:
    """``value`` as plain JSON types; anything JSON cannot hold is stored as its ``repr``."""
    return json.loads(json.dumps(value, default=repr))


def run_ids(*keys: np.ndarray) -> np.ndarray:
    """Number the contiguous runs of rows over which every key array stays constant (0, 1, ...)."""
    if not keys:
        raise ValueError("run_ids needs at least one key array")
    size = len(keys[0])
    change = np.zeros(size, dtype=bool)
    for key in keys:
        key = np.asarray(key)
        if key.shape != (size,):
            raise ValueError(f"key arrays must all have shape ({size},), got {key.shape}")
        change[1:] |= key[1:] != key[:-1]
    return np.cumsum(change, dtype=np.int64)


def chronological_split(groups: np.ndarray, test_fraction: float = 0.2) -> np.ndarray:
    """Mark the last ``test_fraction`` of each group's rows as test (1), the rest as train (0).

    Rows are assumed to be in recording order; ``groups`` is a (T,) array of group ids (a
    state, a segment, or one group for a whole log). The number of test rows of a group is
    ``round(size * test_fraction)``, so 10,000 rows give the study's 8,000 / 2,000.
    """
    if not (isinstance(test_fraction, (int, float)) and 0.0 <= float(test_fraction) < 1.0):
        raise ValueError(f"test_fraction must be in [0, 1), got {test_fraction!r}")
    groups = np.asarray(groups)
    if groups.ndim != 1:
        raise ValueError(f"groups must have shape (T,), got {groups.shape}")
    split = np.zeros(groups.shape[0], dtype=np.uint8)
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        n_test = int(round(idx.size * float(test_fraction)))
        if n_test:
            split[idx[idx.size - n_test :]] = TEST
    return split


def _json_ready(meta: dict) -> dict:
    try:
        return json.loads(json.dumps(meta, allow_nan=False))
    except (TypeError, ValueError) as err:
        raise ValueError(f"meta must be JSON-serialisable (no NaN): {err}") from err


@dataclass
class CurrentDataset:
    """Current samples, one row per sample, with labels, time, segments and a train/test split.

    - ``x``: (T, C) float32, currents [A] (or the sensor's unit).
    - ``y``: (T,) int64 index into ``label_names``, or None for an unlabelled log.
    - ``t``: (T,) float64 sample time [s], strictly increasing within a segment.
    - ``segment``: (T,) int64 id of the contiguous recording of a sample; windows never
      span two segments.
    - ``split``: (T,) uint8, 0 = train, 1 = test. ``meta["validation_groups"]`` may name
      whole groups of the training part that validate (see :mod:`predictors.datasets.splits`).
    - ``sample_rate_hz``: the nominal sample rate [Hz].
    - ``meta``: JSON-serialisable provenance (source, config, seed, version, credit, ...).
    - ``group``: (T,) int64 index into ``group_names``, the unit a split never cuts (a
      recording, a robot); None: the segments are the groups.
    """

    x: np.ndarray
    y: np.ndarray | None
    t: np.ndarray
    segment: np.ndarray
    split: np.ndarray
    channel_names: tuple[str, ...]
    label_names: tuple[str, ...]
    sample_rate_hz: float
    meta: dict = field(default_factory=dict)
    group: np.ndarray | None = None
    group_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        x = np.asarray(self.x)
        if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
            raise ValueError(f"x must have shape (T, C) with T, C >= 1, got {x.shape}")
        if not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
            raise ValueError(f"x must hold real numbers, got dtype {x.dtype}")
        x = np.ascontiguousarray(x, dtype=np.float32)
        if not np.all(np.isfinite(x)):
            row = int(np.argmax(~np.isfinite(x).all(axis=1)))
            raise ValueError(f"x must be finite (no NaN or inf); first bad row {row}")
        n = x.shape[0]
        self.x = x

        self.channel_names = tuple(str(c) for c in self.channel_names)
        if len(self.channel_names) != x.shape[1]:
            raise ValueError(
                f"channel_names must have one name per column of x ({x.shape[1]}), "
                f"got {len(self.channel_names)}"
            )
        self.label_names = tuple(str(c) for c in self.label_names)

        if self.y is not None:
            y = np.asarray(self.y)
            if y.shape != (n,):
                raise ValueError(f"y must have shape ({n},), got {y.shape}")
            if not (np.issubdtype(y.dtype, np.integer) or y.dtype == np.bool_):
                raise ValueError(f"y must hold integer label indices, got dtype {y.dtype}")
            y = y.astype(np.int64)
            if not self.label_names:
                raise ValueError("label_names must not be empty when y is given")
            if y.min() < 0 or y.max() >= len(self.label_names):
                raise ValueError(
                    f"y must be in 0..{len(self.label_names) - 1} (indices into label_names), "
                    f"got values in {int(y.min())}..{int(y.max())}"
                )
            self.y = y

        t = np.asarray(self.t, dtype=np.float64)
        if t.shape != (n,):
            raise ValueError(f"t must have shape ({n},), got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError("t must be finite")
        self.t = np.ascontiguousarray(t)

        segment = np.asarray(self.segment)
        if segment.shape != (n,) or not np.issubdtype(segment.dtype, np.integer):
            raise ValueError(
                f"segment must be a ({n},) integer array, got {segment.shape} {segment.dtype}"
            )
        self.segment = segment.astype(np.int64)
        same = self.segment[1:] == self.segment[:-1]
        if np.any(same & (np.diff(self.t) <= 0)):
            row = int(np.argmax(same & (np.diff(self.t) <= 0))) + 1
            raise ValueError(f"t must be strictly increasing within a segment; row {row} is not")

        split = np.asarray(self.split)
        if split.shape != (n,) or not (
            np.issubdtype(split.dtype, np.integer) or split.dtype == np.bool_
        ):
            raise ValueError(
                f"split must be a ({n},) integer array, got {split.shape} {split.dtype}"
            )
        if not np.isin(split, tuple(SPLIT_NAMES)).all():
            raise ValueError("split must hold only 0 (train) and 1 (test)")
        self.split = split.astype(np.uint8)
        self._check_group(n)

        rate = self.sample_rate_hz
        if isinstance(rate, bool) or not isinstance(rate, (int, float, np.floating, np.integer)):
            raise ValueError(f"sample_rate_hz must be a positive number, got {rate!r}")
        if not (np.isfinite(rate) and rate > 0):
            raise ValueError(f"sample_rate_hz must be a positive finite number [Hz], got {rate!r}")
        self.sample_rate_hz = float(rate)
        if not isinstance(self.meta, dict):
            raise ValueError(f"meta must be a dict, got {type(self.meta).__name__}")
        self.meta = _json_ready(self.meta)

    def _check_group(self, n: int) -> None:
        self.group_names = tuple(str(g) for g in self.group_names)
        if self.group is None:
            if self.group_names:
                raise ValueError("group_names given without a group array")
            return
        group = np.asarray(self.group)
        if group.shape != (n,) or not np.issubdtype(group.dtype, np.integer):
            raise ValueError(
                f"group must be a ({n},) integer array, got {group.shape} {group.dtype}"
            )
        if not self.group_names or len(set(self.group_names)) != len(self.group_names):
            raise ValueError("group_names must be distinct and non-empty when group is given")
        if group.min() < 0 or group.max() >= len(self.group_names):
            raise ValueError(
                f"group must be in 0..{len(self.group_names) - 1} (indices into group_names), "
                f"got values in {int(group.min())}..{int(group.max())}"
            )
        self.group = group.astype(np.int64)

    # ----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_channels(self) -> int:
        """Number of current channels C."""
        return int(self.x.shape[1])

    @property
    def n_segments(self) -> int:
        """Number of contiguous recordings (runs of equal segment id)."""
        return int(run_ids(self.segment)[-1]) + 1

    def label_counts(self, split: int | None = None) -> dict[str, int]:
        """Samples per label name (all rows, or one split code); empty for an unlabelled set."""
        if self.y is None:
            return {}
        y = self.y if split is None else self.y[self.split == _check_split(split)]
        counts = np.bincount(y, minlength=len(self.label_names))
        return {name: int(c) for name, c in zip(self.label_names, counts, strict=True)}

    def subset(self, split: int) -> CurrentDataset:
        """The rows of one split (0 = train, 1 = test, 2 = validation) as a new data set."""
        keep = self.split == _check_split(split)
        if not keep.any():
            raise ValueError(f"split {split} has no rows")
        return CurrentDataset(
            x=self.x[keep],
            y=None if self.y is None else self.y[keep],
            t=self.t[keep],
            segment=self.segment[keep],
            split=self.split[keep],
            channel_names=self.channel_names,
            label_names=self.label_names,
            sample_rate_hz=self.sample_rate_hz,
            meta={**self.meta, "subset": SPLIT_NAMES[int(split)]},
            group=None if self.group is None else self.group[keep],
            group_names=self.group_names,
        )

    def summary(self) -> str:
        """A few lines for a person: size, rate, channels, segments, samples per label and split."""
        lines = [
            f"{len(self)} samples x {self.n_channels} channels at {self.sample_rate_hz:g} Hz, "
            f"{self.n_segments} segment(s); train {int((self.split == TRAIN).sum())}, "
            f"test {int((self.split == TEST).sum())}",
            f"channels: {', '.join(self.channel_names)}",
        ]
        if self.group is not None:
            shown = ", ".join(self.group_names[:_MAX_SHOWN_GROUPS])
            more = " ..." if len(self.group_names) > _MAX_SHOWN_GROUPS else ""
            lines.append(f"groups: {len(self.group_names)} ({shown}{more})")
        if self.y is not None:
            train, test = self.label_counts(TRAIN), self.label_counts(TEST)
            width = max(len(name) for name in self.label_names)
            lines.append("samples per label (train / test):")
            lines += [
                f"  {name:<{width}}  {train[name]:>7} / {test[name]:>7}"
                for name in self.label_names
            ]
        else:
            lines.append("unlabelled")
        dropped = self.meta.get("dropped_rows")
        if dropped:
            lines.append(f"dropped rows (empty or non-finite fields): {dropped}")
        return "\n".join(lines)

    # ----------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write one ``.npz`` (no pickled objects) atomically and return its path."""
        path = Path(path)
        arrays = {
            "format": np.array(FORMAT_TAG),
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "x": self.x,
            "t": self.t,
            "segment": self.segment,
            "split": self.split,
            "channel_names": np.array(self.channel_names, dtype=np.str_),
            "label_names": np.array(self.label_names, dtype=np.str_).reshape(-1),
            "sample_rate_hz": np.array(self.sample_rate_hz, dtype=np.float64),
            "meta": np.array(json.dumps(self.meta, allow_nan=False)),
        }
        if self.y is not None:
            arrays["y"] = self.y
        if self.group is not None:
            arrays["group"] = self.group
            arrays["group_names"] = np.array(self.group_names, dtype=np.str_).reshape(-1)
        with atomic_write(path) as handle:
            _write_npz(handle, arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> CurrentDataset:
        """Read a file written by :meth:`save`; a corrupt or foreign file raises ValueError."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no data set file at {path}")
        if not zipfile.is_zipfile(path):
            raise ValueError(f"{path} is not a readable scara-pdm data set (.npz): not a zip file")
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {key: npz[key] for key in npz.files}
        except Exception as err:  # zip, zlib, .npy header or pickle refusals of a damaged file
            raise ValueError(f"{path} is not a readable scara-pdm data set (.npz): {err}") from err
        tag = arrays.get("format")
        if tag is None or tag.shape != () or str(tag) != FORMAT_TAG:
            raise ValueError(
                f"{path} is not a scara-pdm data set (missing format tag {FORMAT_TAG!r})"
            )
        version = int(arrays.get("format_version", np.array(-1)))
        if version != FORMAT_VERSION:
            raise ValueError(
                f"{path} has data set format version {version}; this code reads {FORMAT_VERSION}"
            )
        expected = {
            "x": (2, np.float32),
            "t": (1, np.float64),
            "segment": (1, np.int64),
            "split": (1, np.uint8),
            "channel_names": (1, np.str_),
            "label_names": (1, np.str_),
            "sample_rate_hz": (0, np.float64),
            "meta": (0, np.str_),
        }
        if "y" in arrays:
            expected["y"] = (1, np.int64)
        if "group" in arrays:
            expected["group"] = (1, np.int64)
            expected["group_names"] = (1, np.str_)
        for key, (ndim, dtype) in expected.items():
            arr = arrays.get(key)
            if arr is None:
                raise ValueError(f"{path} is damaged: array {key!r} is missing")
            ok_dtype = np.issubdtype(arr.dtype, dtype) if dtype is np.str_ else arr.dtype == dtype
            if arr.ndim != ndim or not ok_dtype:
                raise ValueError(
                    f"{path} is damaged: {key!r} has shape {arr.shape} dtype {arr.dtype}, "
                    f"expected {ndim}-d {np.dtype(dtype).name}"
                )
        try:
            meta = json.loads(str(arrays["meta"]))
        except json.JSONDecodeError as err:
            raise ValueError(f"{path} is damaged: meta is not valid JSON ({err})") from err
        if not isinstance(meta, dict):
            raise ValueError(f"{path} is damaged: meta is not a JSON object")
        try:
            return cls(
                x=arrays["x"],
                y=arrays.get("y"),
                t=arrays["t"],
                segment=arrays["segment"],
                split=arrays["split"],
                channel_names=tuple(arrays["channel_names"].tolist()),
                label_names=tuple(arrays["label_names"].tolist()),
                sample_rate_hz=float(arrays["sample_rate_hz"]),
                meta=meta,
                group=arrays.get("group"),
                group_names=tuple(arrays["group_names"].tolist()) if "group" in arrays else (),
            )
        except ValueError as err:
            raise ValueError(f"{path} is damaged: {err}") from err


def _write_npz(handle, arrays: dict[str, np.ndarray]) -> None:
    """A compressed ``.npz`` as ``np.savez_compressed`` writes it, with fixed member times so
    that equal data give equal bytes."""
    with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, arr in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(arr), allow_pickle=False)


def _check_split(split: object) -> int:
    if isinstance(split, bool) or split not in SPLIT_NAMES:
        raise ValueError(f"split must be 0 (train) or 1 (test), got {split!r}")
    return int(split)
