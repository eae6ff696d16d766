"""Grouped train/test splits and cross-validation folds of a :class:`CurrentDataset`.

A *group* is the unit no split may cut (a recording, a robot): by default the segments, or
the log's group/segment column. The kinds follow scikit-learn: ``holdout`` keeps the data
set's own (chronological) split, ``leave-one-group-out`` is ``LeaveOneGroupOut``,
``group-kfold:K`` is ``StratifiedGroupKFold`` (``GroupKFold`` for an unlabelled set), and
``test_groups`` names a fixed hold-out. A fold that leaves a class out of training is refused.
Validation for early stopping and BO may be whole training groups
(``meta["validation_groups"]``) instead of the tail of each training recording, and may
rotate over several disjoint choices of them (``meta["validation_rotations"]``), so that BO
does not select on one robot alone.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from predictors.datasets.container import (
    TEST,
    TRAIN,
    VALIDATION_GROUPS_KEY,
    VALIDATION_ROTATIONS_KEY,
    CurrentDataset,
    run_ids,
)

#: The split kinds of ``--cv`` (``group-kfold`` takes its K as ``group-kfold:K``).
CV_KINDS: tuple[str, ...] = ("holdout", "leave-one-group-out", "group-kfold")
#: How the training part validates: the tail of each training recording, or whole groups.
VALIDATION_KINDS: tuple[str, ...] = ("tail", "groups")
#: The share of each class's training groups that validate with ``validation="groups"``.
DEFAULT_VAL_GROUP_FRACTION: float = 0.2
#: The share of each training run's windows that validate with ``validation="tail"``
#: (:class:`predictors.training.TrainConfig`'s ``val_fraction``).
TAIL_VAL_FRACTION: float = 0.2
#: The fewest folds of a K-fold split.
MIN_FOLDS = 2


@dataclass(frozen=True)
class SplitSpec:
    """How to split: ``kind`` (:data:`CV_KINDS`), ``n_splits`` (K of ``group-kfold``),
    ``test_groups`` (a fixed hold-out by group name, with ``kind="holdout"``),
    ``allow_missing_classes`` (accept a fold whose training part lacks a class),
    ``validation`` (:data:`VALIDATION_KINDS`), ``val_fraction`` (share of each class's
    training groups that validate, ``validation="groups"`` only) and ``val_rotations`` (that
    many disjoint choices of validation groups, taken in turn: BO scores a trial by its mean
    validation loss over them, and the members of a seed ensemble validate on each in turn;
    1: one choice, as before; > 1 needs ``validation="groups"``)."""

    kind: str = "holdout"
    n_splits: int | None = None
    test_groups: tuple[str, ...] = ()
    allow_missing_classes: bool = False
    validation: str = "tail"
    val_fraction: float = DEFAULT_VAL_GROUP_FRACTION
    val_rotations: int = 1

    def __post_init__(self) -> None:
        if self.kind not in CV_KINDS:
            raise ValueError(f"cv kind must be one of {list(CV_KINDS)}, got {self.kind!r}")
        if self.kind == "group-kfold":
            k = self.n_splits
            if isinstance(k, bool) or not isinstance(k, int) or k < MIN_FOLDS:
                raise ValueError(f"--cv group-kfold:K needs an integer K >= {MIN_FOLDS}, got {k!r}")
        elif self.n_splits is not None:
            raise ValueError(f"n_splits applies to group-kfold only, not {self.kind!r}")
        object.__setattr__(self, "test_groups", tuple(str(g) for g in self.test_groups))
        if self.test_groups and self.kind != "holdout":
            raise ValueError(
                f"--test-groups is a fixed hold-out: it cannot be combined with --cv {self.cv}"
            )
        if len(set(self.test_groups)) != len(self.test_groups):
            raise ValueError(f"--test-groups must be distinct, got {list(self.test_groups)}")
        if self.validation not in VALIDATION_KINDS:
            raise ValueError(
                f"validation must be one of {list(VALIDATION_KINDS)}, got {self.validation!r}"
            )
        frac = self.val_fraction
        if isinstance(frac, bool) or not isinstance(frac, (int, float)) or not 0 < frac < 1:
            raise ValueError(f"val_fraction must be in (0, 1), got {frac!r}")
        r = self.val_rotations
        if isinstance(r, bool) or not isinstance(r, int) or r < 1:
            raise ValueError(f"val_rotations must be an integer >= 1, got {r!r}")
        if r > 1 and self.validation != "groups":
            raise ValueError(
                f"val_rotations={r} rotates whole validation groups: it needs "
                f"validation='groups', got validation={self.validation!r}"
            )

    @property
    def cv(self) -> str:
        """The ``--cv`` text of this spec."""
        return f"group-kfold:{self.n_splits}" if self.kind == "group-kfold" else self.kind

    def rule(self, group_column: str | None = None) -> str:
        """The split rule in words, for reports."""
        unit = f"groups of column {group_column!r}" if group_column else "segments"
        if self.test_groups:
            text = f"fixed hold-out: test = {unit} {', '.join(self.test_groups)}; rest train"
        elif self.kind == "holdout":
            text = "hold-out: the data set's own split"
        elif self.kind == "leave-one-group-out":
            text = f"leave-one-group-out over {unit} (sklearn LeaveOneGroupOut)"
        else:
            text = (
                f"{self.n_splits}-fold grouped cross-validation over {unit}, stratified by "
                "label (sklearn StratifiedGroupKFold)"
            )
        if self.validation == "groups":
            text += (
                f"; validation: whole training groups ({self.val_fraction:g} of each "
                "class's groups)"
            )
            if self.val_rotations > 1:
                text += f", rotated over {self.val_rotations} disjoint choices"
        else:
            text += "; validation: the tail of each training recording"
        return text

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        d = dataclasses.asdict(self)
        d["test_groups"] = list(self.test_groups)
        d["cv"] = self.cv
        return d


def parse_cv(text: str) -> tuple[str, int | None]:
    """``holdout``, ``leave-one-group-out`` or ``group-kfold:K`` as ``(kind, K)``."""
    value = str(text).strip().lower()
    if value in ("holdout", "leave-one-group-out", "logo"):
        return ("leave-one-group-out" if value == "logo" else value), None
    if value.startswith("group-kfold"):
        _, _, k = value.partition(":")
        try:
            n = int(k)
        except ValueError:
            n = -1
        if n < MIN_FOLDS:
            raise ValueError(f"--cv group-kfold:K needs an integer K >= {MIN_FOLDS}, got {text!r}")
        return "group-kfold", n
    raise ValueError(
        f"--cv must be holdout, leave-one-group-out or group-kfold:K (K >= {MIN_FOLDS}), "
        f"got {text!r}"
    )


def split_spec(
    cv: str | SplitSpec | None = None,
    *,
    test_groups: str | Sequence[str] | None = None,
    allow_missing_classes: bool = False,
    validation: str | None = None,
    val_rotations: int | None = None,
) -> SplitSpec:
    """A :class:`SplitSpec` from the command-line forms (``cv`` text, ``"A,B"`` groups)."""
    if isinstance(cv, SplitSpec):
        spec = cv
    else:
        kind, k = parse_cv(cv or "holdout")
        spec = SplitSpec(kind=kind, n_splits=k)
    if isinstance(test_groups, str):
        test_groups = [g.strip() for g in test_groups.split(",") if g.strip()]
        if not test_groups:
            raise ValueError("--test-groups must name at least one group, as A,B")
    changes: dict[str, Any] = {}
    if test_groups:
        changes["test_groups"] = tuple(test_groups)
    if allow_missing_classes:
        changes["allow_missing_classes"] = True
    if validation is not None:
        changes["validation"] = validation
    if val_rotations is not None:
        changes["val_rotations"] = val_rotations
    return dataclasses.replace(spec, **changes) if changes else spec


@dataclass
class Fold:
    """One train/test split: its ``split`` array (T,) and the group names of each part."""

    index: int
    split: np.ndarray
    train_groups: tuple[str, ...]
    test_groups: tuple[str, ...]
    validation_rotations: tuple[tuple[str, ...], ...] = ()
    untested_classes: tuple[str, ...] = ()
    untrained_classes: tuple[str, ...] = ()

    @property
    def validation_groups(self) -> tuple[str, ...]:
        """The groups that validate first (rotation 0); empty: the tails."""
        return self.validation_rotations[0] if self.validation_rotations else ()

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (without the split array)."""
        return {
            "index": self.index,
            "train_groups": list(self.train_groups),
            "validation_groups": list(self.validation_groups),
            "validation_rotations": [list(r) for r in self.validation_rotations],
            "test_groups": list(self.test_groups),
            "untested_classes": list(self.untested_classes),
            "untrained_classes": list(self.untrained_classes),
        }


def dataset_groups(ds: CurrentDataset) -> tuple[np.ndarray, tuple[str, ...]]:
    """The group index of every row and the group names: the data set's ``group`` when it has
    one, else its segments (``segment 0``, ``segment 1``, ...)."""
    if ds.group is not None:
        return ds.group, ds.group_names
    codes = run_ids(ds.segment)
    return codes, tuple(f"segment {i}" for i in range(int(codes[-1]) + 1))


def make_folds(ds: CurrentDataset, spec: SplitSpec, *, check: bool = True) -> list[Fold]:
    """The folds of ``spec`` over ``ds``'s groups, each checked for classes it fails to train
    on (ValueError naming the class and fold unless ``spec.allow_missing_classes``)."""
    codes, names = dataset_groups(ds)
    present = np.unique(codes)
    splits: list[np.ndarray] = []
    if spec.test_groups:
        lookup = {n: i for i, n in enumerate(names)}
        unknown = [g for g in spec.test_groups if g not in lookup]
        if unknown:
            shown = ", ".join(names[:40])
            raise ValueError(f"--test-groups {unknown} are not groups of the data; groups: {shown}")
        test = np.isin(codes, [lookup[g] for g in spec.test_groups])
        splits.append(np.where(test, TEST, TRAIN).astype(np.uint8))
    elif spec.kind == "holdout":
        splits.append(ds.split.copy())
    else:
        splits = _sklearn_splits(ds, codes, present, names, spec)
    folds = []
    for i, split in enumerate(splits):
        fold = _describe(ds, codes, names, i, split)
        if spec.validation == "groups":
            fold.validation_rotations = tuple(
                _validation_groups(ds, codes, names, split, spec.val_fraction, r)
                for r in range(spec.val_rotations)
            )
            _check_rotations(fold, spec)
        if check:
            _check_classes(fold, spec, len(splits))
        folds.append(fold)
    return folds


def _sklearn_splits(
    ds: CurrentDataset,
    codes: np.ndarray,
    present: np.ndarray,
    names: tuple[str, ...],
    spec: SplitSpec,
) -> list[np.ndarray]:
    from sklearn.model_selection import GroupKFold, LeaveOneGroupOut, StratifiedGroupKFold

    n_groups = int(present.size)
    if n_groups < MIN_FOLDS:
        raise ValueError(
            f"--cv {spec.cv} needs at least {MIN_FOLDS} groups; the data have {n_groups} "
            f"({', '.join(names[g] for g in present)}): give --group-column or --segment-column"
        )
    if spec.kind == "leave-one-group-out":
        splitter: Any = LeaveOneGroupOut()
    else:
        if spec.n_splits > n_groups:
            raise ValueError(
                f"--cv group-kfold:K must have K <= the number of groups ({n_groups}), "
                f"got K={spec.n_splits}"
            )
        splitter = (
            GroupKFold(spec.n_splits) if ds.y is None else StratifiedGroupKFold(spec.n_splits)
        )
    y = np.zeros(len(ds), dtype=np.int64) if ds.y is None else ds.y
    out = []
    for _, test_idx in splitter.split(np.zeros((len(ds), 1)), y, groups=codes):
        split = np.full(len(ds), TRAIN, dtype=np.uint8)
        split[test_idx] = TEST
        out.append(split)
    return out


def _names_of(codes: np.ndarray, names: tuple[str, ...], rows: np.ndarray) -> tuple[str, ...]:
    return tuple(names[g] for g in np.unique(codes[rows]))


def _describe(
    ds: CurrentDataset, codes: np.ndarray, names: tuple[str, ...], index: int, split: np.ndarray
) -> Fold:
    train, test = split == TRAIN, split == TEST
    untested: tuple[str, ...] = ()
    untrained: tuple[str, ...] = ()
    if ds.y is not None:
        labels = np.unique(ds.y)
        untrained = tuple(ds.label_names[k] for k in labels if not (ds.y[train] == k).any())
        untested = tuple(ds.label_names[k] for k in labels if not (ds.y[test] == k).any())
    return Fold(
        index=index,
        split=split,
        train_groups=_names_of(codes, names, train),
        test_groups=_names_of(codes, names, test),
        untested_classes=untested,
        untrained_classes=untrained,
    )


def _check_classes(fold: Fold, spec: SplitSpec, n_folds: int) -> None:
    if not fold.test_groups:
        raise ValueError(f"fold {fold.index} of --cv {spec.cv} has no test rows")
    if not fold.train_groups:
        raise ValueError(f"fold {fold.index} of --cv {spec.cv} has no training rows")
    if fold.untrained_classes and not spec.allow_missing_classes:
        raise ValueError(
            f"fold {fold.index} of {n_folds} (--cv {spec.cv}"
            + (f", --test-groups {','.join(spec.test_groups)}" if spec.test_groups else "")
            + f") leaves class(es) {list(fold.untrained_classes)} out of training: its test "
            f"groups {list(fold.test_groups)[:10]} hold every row of them. Choose another split "
            "(--cv leave-one-group-out or group-kfold:K over recordings, --test-groups), or "
            "give --allow-missing-classes to score such a fold anyway"
        )


def _validation_groups(
    ds: CurrentDataset,
    codes: np.ndarray,
    names: tuple[str, ...],
    split: np.ndarray,
    fraction: float,
    rotation: int = 0,
) -> tuple[str, ...]:
    """Whole training groups that validate: per class (a group's commonest label),
    ``round(n * fraction)`` of its ``n`` training groups (at least one when ``n >= 2``, never
    all), so that every class keeps training rows and validates where it has two groups.
    Rotation 0 takes the last of them, rotation ``r`` the ones ``r`` such blocks earlier
    (cyclically)."""
    train = split == TRAIN
    order = list(dict.fromkeys(codes[train].tolist()))  # first appearance
    if ds.y is None:
        by_class = {0: order}
    else:
        by_class: dict[int, list[int]] = {}
        for g in order:
            rows = train & (codes == g)
            by_class.setdefault(int(np.bincount(ds.y[rows]).argmax()), []).append(g)
    chosen: list[int] = []
    for groups in by_class.values():
        if len(groups) >= MIN_FOLDS:
            n_val = min(len(groups) - 1, max(1, int(round(len(groups) * fraction))))
            end = len(groups) - rotation * n_val
            chosen += [groups[i % len(groups)] for i in range(end - n_val, end)]
    if ds.y is not None:  # a class that is only a minority inside validation groups stays
        for k in np.unique(ds.y[train]):
            keeps = train & ~np.isin(codes, chosen) & (ds.y == k)
            if not keeps.any():
                holders = [g for g in chosen if (train & (codes == g) & (ds.y == k)).any()]
                chosen.remove(holders[-1])
    return tuple(names[g] for g in sorted(chosen, key=order.index))


def _check_rotations(fold: Fold, spec: SplitSpec) -> None:
    """Refuse rotations that repeat a choice (too few training groups for that many)."""
    distinct = len({frozenset(r) for r in fold.validation_rotations})
    if distinct < len(fold.validation_rotations):
        raise ValueError(
            f"val_rotations={spec.val_rotations} needs that many different choices of "
            f"validation groups; fold {fold.index}'s {len(fold.train_groups)} training groups "
            f"give {distinct}: lower --val-rotations"
        )


def fold_dataset(ds: CurrentDataset, fold: Fold, spec: SplitSpec | None = None) -> CurrentDataset:
    """``ds`` with the fold's split, and its validation groups and rule in ``meta``."""
    meta = {
        **ds.meta,
        "fold": fold.index,
        VALIDATION_GROUPS_KEY: list(fold.validation_groups),
        VALIDATION_ROTATIONS_KEY: [list(r) for r in fold.validation_rotations],
    }
    if spec is not None and (spec.kind != "holdout" or spec.test_groups):
        meta["split_rule"] = spec.rule(ds.meta.get("columns", {}).get("group_column"))
    return dataclasses.replace(ds, split=fold.split, meta=meta)


def validation_rows(ds: CurrentDataset) -> np.ndarray | None:
    """The training rows in the groups named by ``meta["validation_groups"]`` (a bool (T,)
    array), or None when the data set names none (validation: the tail of each recording)."""
    wanted = ds.meta.get(VALIDATION_GROUPS_KEY) or []
    if not wanted:
        return None
    codes, names = dataset_groups(ds)
    lookup = {n: i for i, n in enumerate(names)}
    unknown = [g for g in wanted if g not in lookup]
    if unknown:
        raise ValueError(f"meta[{VALIDATION_GROUPS_KEY!r}] names unknown groups {unknown}")
    return (ds.split == TRAIN) & np.isin(codes, [lookup[g] for g in wanted])


def validation_rotation_count(datasets: CurrentDataset | Sequence[CurrentDataset]) -> int:
    """How many rotations of validation groups the data sets name (1: one choice or none)."""
    items = [datasets] if isinstance(datasets, CurrentDataset) else list(datasets)
    return max([len(ds.meta.get(VALIDATION_ROTATIONS_KEY) or ()) for ds in items] + [1])


def with_validation_rotation(
    datasets: CurrentDataset | Sequence[CurrentDataset], rotation: int
) -> CurrentDataset | list[CurrentDataset]:
    """The data sets with rotation ``rotation`` (modulo their count) as their validation
    groups; a data set naming no rotations is returned as it is."""

    def rotated(ds: CurrentDataset) -> CurrentDataset:
        rotations = ds.meta.get(VALIDATION_ROTATIONS_KEY) or []
        if len(rotations) < 2:
            return ds
        meta = {**ds.meta, VALIDATION_GROUPS_KEY: list(rotations[rotation % len(rotations)])}
        return dataclasses.replace(ds, meta=meta)

    if isinstance(datasets, CurrentDataset):
        return rotated(datasets)
    return [rotated(ds) for ds in datasets]


def validation_parts(ds: CurrentDataset) -> tuple[CurrentDataset, CurrentDataset] | None:
    """``(fit, validate)``: two views of ``ds`` whose training parts (split 0) are the rows
    that fit and the rows of the validation groups; None without validation groups."""
    val = validation_rows(ds)
    if val is None:
        return None
    fit = dataclasses.replace(ds, split=np.where(val, TEST, ds.split).astype(np.uint8))
    check = np.where(val, TRAIN, TEST).astype(np.uint8)
    return fit, dataclasses.replace(ds, split=check)


def split_counts(ds: CurrentDataset, tail_fraction: float = TAIL_VAL_FRACTION) -> dict[str, Any]:
    """Samples per label in the fitting, validation and test parts of ``ds``.

    With validation groups the validation rows are theirs; without, the last
    ``tail_fraction`` of each training run (an estimate in samples of the windows that
    validate)."""
    val = validation_rows(ds)
    if val is None:
        val = np.zeros(len(ds), dtype=bool)
        runs = run_ids(ds.segment, ds.split)
        train = ds.split == TRAIN
        for r in np.unique(runs[train]):
            idx = np.flatnonzero(runs == r)
            n_val = int(round(idx.size * tail_fraction))
            if n_val:
                val[idx[idx.size - n_val :]] = True
    fit = (ds.split == TRAIN) & ~val
    test = ds.split == TEST
    if ds.y is None:
        return {
            "(all)": {
                "train": int(fit.sum()),
                "validation": int(val.sum()),
                "test": int(test.sum()),
            }
        }
    k = len(ds.label_names)
    parts = {
        name: np.bincount(ds.y[mask], minlength=k)
        for name, mask in (("train", fit), ("validation", val), ("test", test))
    }
    return {
        label: {name: int(counts[i]) for name, counts in parts.items()}
        for i, label in enumerate(ds.label_names)
    }
