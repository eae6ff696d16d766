"""A joint's wear read from its own features: gradient-boosted regression trees per joint.

The warm start fits, on its teacher's runs, how each joint's true wear follows from that
joint's read-out columns (:class:`agents.engineered_features.PolicyFeatures` ``joint_columns``: its
peak and level ratios, slow and fast, and the rise of some quantiles of its current). The mapping
is not linear: a shoulder whose magnet weakens reads, at a wear of 0.35, what a sound shoulder
reads at 0.9, and the rise of its median tells the two apart only jointly with the ratios.
A linear read-out fitted over all wears splits that difference, so its largest-joint value
serves a threshold rule well only in a narrow band of thresholds; boosted trees follow the
joint's own curve and give a broad band (``studies/maintenance_rules.py``).

The trees are fitted with scikit-learn's :class:`~sklearn.ensemble.HistGradientBoostingRegressor`
and kept as plain arrays (:class:`JointTrees`), so an agent file stores them as JSON numbers
and reads them without unpickling anything; :meth:`WearReadout.predict` evaluates them with
numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Rows per block of :meth:`WearReadout.predict` (bounds the (rows, trees) index arrays).
PREDICT_BLOCK_ROWS = 4096


@dataclass(frozen=True)
class TreeSettings:
    """Settings of the boosted trees (:func:`fit_wear_readout`): ``trees`` boosting rounds of
    trees of at most ``max_leaves`` leaves with at least ``min_leaf_periods`` periods each,
    each round's step scaled by ``learning_rate``; each period weighted by
    :func:`band_weights` with bands ``band_width`` wide [wear] and power ``balance`` (0: all
    periods alike)."""

    trees: int = 100
    learning_rate: float = 0.1
    max_leaves: int = 7
    min_leaf_periods: int = 50
    band_width: float = 0.1
    balance: float = 1.0

    def __post_init__(self) -> None:
        for name, lo, hi in (("trees", 1, 10_000), ("max_leaves", 2, 1024)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ValueError(f"{name} must be an integer in {lo}..{hi}, got {v!r}")
        v = self.min_leaf_periods
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"min_leaf_periods must be an integer >= 1, got {v!r}")
        if not 0.0 < self.learning_rate <= 1.0:
            raise ValueError(f"learning_rate must lie in (0, 1], got {self.learning_rate!r}")
        if not 0.0 < self.band_width <= 1.0:
            raise ValueError(f"band_width must lie in (0, 1] (wear), got {self.band_width!r}")
        if not 0.0 <= self.balance <= 2.0:
            raise ValueError(f"balance must lie in [0, 2], got {self.balance!r}")


@dataclass(frozen=True, eq=False)
class JointTrees:
    """One joint's ensemble as flat node arrays: ``baseline`` plus, per tree (starting at
    ``roots``), the value of the leaf its row reaches. An inner node sends a row to ``left``
    when its ``feature`` column is at most ``threshold``, else to ``right``; a leaf points to
    itself on both sides, so every row can take ``depth`` steps."""

    baseline: float
    roots: np.ndarray
    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    value: np.ndarray
    depth: int

    def leaf_values(self, x: np.ndarray) -> np.ndarray:
        """The value of the leaf each row of ``x`` (rows, columns) reaches in each tree
        (rows, trees)."""
        rows = np.arange(len(x))[:, None]
        node = np.broadcast_to(self.roots, (len(x), len(self.roots)))
        for _ in range(self.depth):
            go_left = x[rows, self.feature[node]] <= self.threshold[node]
            node = np.where(go_left, self.left[node], self.right[node])
        return self.value[node]

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "baseline": self.baseline,
            "roots": self.roots.tolist(),
            "feature": self.feature.tolist(),
            "threshold": [None if math.isinf(t) else t for t in self.threshold.tolist()],
            "left": self.left.tolist(),
            "right": self.right.tolist(),
            "value": self.value.tolist(),
            "depth": self.depth,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], n_columns: int) -> JointTrees:
        """Inverse of :meth:`to_dict`, checked: a malformed ensemble raises ValueError."""
        try:
            nodes = len(data["feature"])
            arrays = {
                "feature": np.asarray(data["feature"], dtype=np.int64),
                "threshold": np.asarray(
                    [math.inf if t is None else t for t in data["threshold"]], dtype=np.float64
                ),
                "left": np.asarray(data["left"], dtype=np.int64),
                "right": np.asarray(data["right"], dtype=np.int64),
                "value": np.asarray(data["value"], dtype=np.float64),
            }
            roots = np.asarray(data["roots"], dtype=np.int64)
            baseline, depth = float(data["baseline"]), data["depth"]
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"a joint's read-out trees are malformed: {exc}") from exc
        if (
            nodes == 0
            or any(a.shape != (nodes,) for a in arrays.values())
            or roots.ndim != 1
            or not len(roots)
            or isinstance(depth, bool)
            or not isinstance(depth, int)
            or depth < 0
            or not math.isfinite(baseline)
            or not np.all(np.isfinite(arrays["value"]))
            or np.any(np.isnan(arrays["threshold"]))
        ):
            raise ValueError(
                "a joint's read-out trees must hold equal-length node lists (feature, "
                "threshold, left, right, value), roots and a depth >= 0"
            )
        links = np.concatenate([arrays["left"], arrays["right"], roots])
        if links.min() < 0 or links.max() >= nodes:
            raise ValueError(f"a joint's read-out trees link outside their {nodes} nodes")
        f = arrays["feature"]
        if f.min() < 0 or f.max() >= n_columns:
            raise ValueError(
                f"a joint's read-out trees read columns outside 0..{n_columns - 1}, got "
                f"{int(f.min())}..{int(f.max())}"
            )
        return cls(baseline=baseline, roots=roots, depth=depth, **arrays)


def _joint_trees(model: Any) -> JointTrees:
    """The flat arrays of a fitted HistGradientBoostingRegressor (numeric columns, no NaN)."""
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("feature", "threshold", "left", "right", "value")
    }
    roots, offset, depth = [], 0, 0
    for (tree,) in model._predictors:
        nodes = tree.nodes
        leaf = nodes["is_leaf"].astype(bool)
        own = np.arange(len(nodes)) + offset
        roots.append(offset)
        parts["feature"].append(np.where(leaf, 0, nodes["feature_idx"]))
        parts["threshold"].append(np.where(leaf, np.inf, nodes["num_threshold"]))
        parts["left"].append(np.where(leaf, own, nodes["left"] + offset))
        parts["right"].append(np.where(leaf, own, nodes["right"] + offset))
        parts["value"].append(np.where(leaf, nodes["value"], 0.0))
        depth = max(depth, int(nodes["depth"].max()))
        offset += len(nodes)
    return JointTrees(
        baseline=float(np.ravel(model._baseline_prediction)[0]),
        roots=np.asarray(roots, dtype=np.int64),
        depth=depth,
        **{k: np.concatenate(v) for k, v in parts.items()},
    )


def readout_ready(columns: np.ndarray) -> np.ndarray:
    """Per joint of the read-out ``columns`` (..., joints, n), whether its references are
    complete: some column but the constant (the last) is set."""
    return np.any(np.asarray(columns)[..., :-1] != 0.0, axis=-1)


@dataclass(frozen=True, eq=False)
class WearReadout:
    """Per joint, the boosted trees that read its wear from its ``n_columns`` read-out
    columns."""

    joints: tuple[JointTrees, ...]
    n_columns: int

    def __post_init__(self) -> None:
        # All joints' trees as one ensemble over the joints' columns side by side, so that a
        # step's read-out walks every tree at once.
        offsets = np.cumsum([0] + [len(t.feature) for t in self.joints])[:-1]
        merged = JointTrees(
            baseline=0.0,
            roots=np.concatenate([t.roots + o for t, o in zip(self.joints, offsets, strict=True)]),
            feature=np.concatenate(
                [t.feature + j * self.n_columns for j, t in enumerate(self.joints)]
            ),
            threshold=np.concatenate([t.threshold for t in self.joints]),
            left=np.concatenate([t.left + o for t, o in zip(self.joints, offsets, strict=True)]),
            right=np.concatenate([t.right + o for t, o in zip(self.joints, offsets, strict=True)]),
            value=np.concatenate([t.value for t in self.joints]),
            depth=max(t.depth for t in self.joints),
        )
        object.__setattr__(self, "_merged", merged)
        object.__setattr__(
            self, "_tree_starts", np.cumsum([0] + [len(t.roots) for t in self.joints])[:-1]
        )
        object.__setattr__(self, "_baselines", np.array([t.baseline for t in self.joints]))

    def predict(self, columns: np.ndarray) -> np.ndarray:
        """Each joint's read-out wear from ``columns`` (..., joints, n) (..., joints); a joint
        whose references are not complete (:func:`readout_ready`) reads 0."""
        x = np.asarray(columns, dtype=np.float64)
        joints = len(self.joints)
        if x.shape[-2:] != (joints, self.n_columns):
            raise ValueError(
                f"read-out columns must end in ({joints}, {self.n_columns}) (joints, "
                f"columns), got {x.shape}"
            )
        flat = x.reshape(-1, joints * self.n_columns)
        per_joint = np.empty((len(flat), joints))
        for lo in range(0, len(flat), PREDICT_BLOCK_ROWS):
            leaves = self._merged.leaf_values(flat[lo : lo + PREDICT_BLOCK_ROWS])
            per_joint[lo : lo + len(leaves)] = np.add.reduceat(leaves, self._tree_starts, axis=1)
        per_joint = (per_joint + self._baselines).reshape(x.shape[:-1])
        return np.where(readout_ready(x), per_joint, 0.0)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {"n_columns": self.n_columns, "joints": [t.to_dict() for t in self.joints]}

    @classmethod
    def from_dict(cls, data: Any, joints: int) -> WearReadout:
        """Inverse of :meth:`to_dict` for ``joints`` joints; a malformed read-out raises
        ValueError."""
        if isinstance(data, WearReadout):
            return data
        if not isinstance(data, dict) or set(data) != {"n_columns", "joints"}:
            raise ValueError(
                "a wear read-out must be a dict with 'n_columns' and 'joints' (one ensemble of "
                f"trees per joint), got {type(data).__name__}"
            )
        n, rows = data["n_columns"], data["joints"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise ValueError(f"a wear read-out's n_columns must be an integer >= 2, got {n!r}")
        if not isinstance(rows, (list, tuple)) or len(rows) != joints:
            raise ValueError(f"a wear read-out must hold {joints} joints' trees")
        return cls(joints=tuple(JointTrees.from_dict(r, n) for r in rows), n_columns=n)


def band_weights(wear: np.ndarray, band_width: float, balance: float) -> np.ndarray:
    """Each period's weight in the fit: the number of periods in its wear band (bands
    ``band_width`` wide from 0) over the fullest band's, to the power ``-balance``.

    Teacher runs spend most periods at low wear and few near failure, so an unweighted fit
    shrinks its read-out at high wear towards the common low wears: where the features leave
    the wear uncertain, the leaf's mean is pulled down by the many lower-wear periods in it.
    With ``balance`` 1 every band weighs alike, and the read-out is least biased where the
    maintenance decision is taken (at high wear)."""
    w = np.asarray(wear, dtype=np.float64)
    band = np.floor(np.maximum(w, 0.0) / band_width).astype(np.int64)
    counts = np.bincount(band)
    return (counts[band] / counts.max()) ** -balance


def fit_wear_readout(
    columns: np.ndarray,
    wear: np.ndarray,
    settings: TreeSettings | None = None,
    seed: int = 0,
    increasing: tuple[int, ...] = (),
) -> WearReadout:
    """Per joint, boosted trees of its true wear on its read-out ``columns`` ((periods, joints,
    n), the constant last) over the periods whose references are complete, weighted by
    :func:`band_weights`; a joint without such periods reads a constant 0.

    Along the columns ``increasing`` (indices) the read-out never falls, whatever the other
    columns read: a feature that only wear raises (a bearing's ripple,
    :data:`agents.feature_config.RIPPLE_RISES`) then cannot lower it. Unconstrained, trees fitted on
    a few robots can read a rising level with a rising ripple as less wear (on one held-out
    robot a worn wrist's read-out fell from 0.85 to 0.76 while its true wear rose to 0.94); on
    average over robots the constraint changes the error little
    (``studies/wear_readout_error.py``)."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    s = settings or TreeSettings()
    x = np.asarray(columns, dtype=np.float64)
    w = np.asarray(wear, dtype=np.float64)
    if x.ndim != 3 or w.shape != x.shape[:2] or x.shape[2] < 2:
        raise ValueError(
            f"columns must be (periods, joints, n >= 2) and wear (periods, joints), got "
            f"{x.shape} and {w.shape}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(w))):
        raise ValueError("columns and wear must be finite")
    n = x.shape[2]
    if not all(
        isinstance(i, int | np.integer) and not isinstance(i, bool) and 0 <= i < n - 1
        for i in increasing
    ):
        raise ValueError(
            f"increasing must hold column indices in 0..{n - 2} (the constant column {n - 1} "
            f"is left out), got {tuple(increasing)!r}"
        )
    chosen = {int(k) for k in increasing}
    monotone = [int(i in chosen) for i in range(n)]
    joints = []
    for j in range(x.shape[1]):
        ready = readout_ready(x[:, j])
        if ready.sum() < 2 * s.min_leaf_periods:
            joints.append(_constant(float(w[ready, j].mean()) if ready.any() else 0.0))
            continue
        model = HistGradientBoostingRegressor(
            max_iter=s.trees,
            learning_rate=s.learning_rate,
            max_leaf_nodes=s.max_leaves,
            min_samples_leaf=s.min_leaf_periods,
            early_stopping=False,
            random_state=seed,
            monotonic_cst=monotone if any(monotone) else None,
        )
        weight = band_weights(w[ready, j], s.band_width, s.balance) if s.balance else None
        model.fit(x[ready, j], w[ready, j], sample_weight=weight)
        joints.append(_joint_trees(model))
    return WearReadout(joints=tuple(joints), n_columns=x.shape[2])


def _constant(value: float) -> JointTrees:
    """An ensemble of one leaf."""
    one = np.zeros(1, dtype=np.int64)
    return JointTrees(
        baseline=value,
        roots=one,
        feature=one,
        threshold=np.full(1, np.inf),
        left=one,
        right=one,
        value=np.zeros(1),
        depth=0,
    )


__all__ = [
    "JointTrees",
    "TreeSettings",
    "WearReadout",
    "band_weights",
    "fit_wear_readout",
    "readout_ready",
]
