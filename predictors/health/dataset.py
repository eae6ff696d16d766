"""The health estimator's data set: recorded decision periods of randomised robots, with
per-joint wear, remaining-useful-life and obstruction labels.

One row is one decision period: its filtered current samples ``x`` (periods, samples,
channels), the speed setting and the maintenance status the observation gave, and the labels
the environment's ``info`` gave (used for training and scoring only, never as inputs). The
periods of one episode are consecutive rows; ``episode`` numbers the episodes (robots), so
that training and validation split by whole robots.

The remaining useful life label (:func:`rul_labels`) is the time until a joint's wear
reaches 1 at the present wear rate: ``(1 - w) / rate``, where ``rate`` [1/s] is the joint's
mean wear growth over the periods within :data:`RUL_RATE_HALF_WINDOW` periods of this one
that run at the same speed setting in the same life (between two maintenances). So it is the
life left at the present speed, and slowing down lengthens it. Where the wear does not grow
(before its onset) it is :data:`RUL_CAP_S`. It is not the realised time to failure, which
differs where the rate changes later (a wear onset, friction that grows with wear, an
obstruction, another speed).

Saved as one ``.npz`` that loads without pickle.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from predictors.datasets.atomic import atomic_write

#: The tag stored in every saved health data set; a file without it is refused.
FORMAT_TAG = "scara-pdm/health-dataset"
FORMAT_VERSION = 1
#: The joints, in output order.
JOINTS: tuple[str, ...] = ("J1", "J2", "J3", "J4")
#: The longest remaining useful life a label gives [s]: a joint whose wear does not grow.
RUL_CAP_S = 1000.0
#: The shortest [s]: below it a joint has as good as failed.
RUL_FLOOR_S = 1.0
#: Periods either side of a period over which its wear rate is averaged.
RUL_RATE_HALF_WINDOW = 10


def life_ids(episode: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """Number the lives: a life starts with an episode and after every maintenance stop (a
    period with ``stop`` set belongs to no life: -1)."""
    episode = np.asarray(episode)
    stop = np.asarray(stop, dtype=bool)
    ids = np.full(episode.shape[0], -1, np.int64)
    current, previous_stop, previous_episode = -1, True, None
    for i in range(episode.shape[0]):
        if stop[i]:
            previous_stop = True
            continue
        if previous_stop or episode[i] != previous_episode:
            current += 1
        ids[i] = current
        previous_stop, previous_episode = False, episode[i]
    return ids


def rul_labels(
    wear: np.ndarray,
    speed: np.ndarray,
    life: np.ndarray,
    period_s: float,
    half_window: int = RUL_RATE_HALF_WINDOW,
) -> np.ndarray:
    """The remaining useful life [s] per period and joint (module docstring): ``(1 - w) /
    rate`` at the present speed, in [:data:`RUL_FLOOR_S`, :data:`RUL_CAP_S`]; ``nan`` in
    stop periods (``life == -1``)."""
    wear = np.asarray(wear, dtype=np.float64)
    if wear.ndim != 2:
        raise ValueError(f"wear must have shape (periods, joints), got {wear.shape}")
    if not period_s > 0:
        raise ValueError(f"period_s must be > 0 [s], got {period_s!r}")
    out = np.full(wear.shape, np.nan)
    for lid in np.unique(life[life >= 0]):
        idx = np.flatnonzero(life == lid)
        w = wear[idx]
        # a period's growth is its change from the period before (none for a life's first)
        growth = np.maximum(np.diff(w, axis=0, prepend=np.nan * w[:1]), 0.0)
        s = np.asarray(speed)[idx]
        for k, i in enumerate(idx):
            lo, hi = max(0, k - half_window), min(idx.size, k + half_window + 1)
            window = growth[lo:hi][s[lo:hi] == s[k]]
            window = window[~np.isnan(window[:, 0])]
            rate = window.mean(axis=0) / period_s if window.size else np.zeros(w.shape[1])
            left = np.clip(1.0 - w[k], 0.0, 1.0)
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(rate > 0, left / np.maximum(rate, 1e-300), RUL_CAP_S)
            out[i] = np.clip(r, RUL_FLOOR_S, RUL_CAP_S)
    return out


@dataclass
class HealthDataset:
    """Recorded periods (module docstring). Shapes: ``x`` (P, S, C) float32 filtered samples;
    ``speed``, ``stop`` (P,); ``wear``, ``rul_s`` (P, 4) [1, s]; ``obstruction`` (P, 4) bool;
    ``episode`` (P,) int. ``channel_names`` name ``x``'s channels; ``meta`` is plain JSON."""

    x: np.ndarray
    speed: np.ndarray
    stop: np.ndarray
    wear: np.ndarray
    rul_s: np.ndarray
    obstruction: np.ndarray
    episode: np.ndarray
    channel_names: tuple[str, ...]
    period_s: float
    filter_n: int
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.x = np.asarray(self.x, dtype=np.float32)
        if self.x.ndim != 3:
            raise ValueError(f"x must have shape (periods, samples, channels), got {self.x.shape}")
        p = self.x.shape[0]
        if p < 1:
            raise ValueError("a health data set needs at least one period")
        if self.x.shape[2] != len(self.channel_names):
            raise ValueError(
                f"x has {self.x.shape[2]} channels, channel_names names {len(self.channel_names)}"
            )
        self.speed = np.asarray(self.speed, dtype=np.float32)
        self.stop = np.asarray(self.stop, dtype=bool)
        self.wear = np.asarray(self.wear, dtype=np.float32)
        self.rul_s = np.asarray(self.rul_s, dtype=np.float32)
        self.obstruction = np.asarray(self.obstruction, dtype=bool)
        self.episode = np.asarray(self.episode, dtype=np.int64)
        for name, shape in (
            ("speed", (p,)),
            ("stop", (p,)),
            ("episode", (p,)),
            ("wear", (p, len(JOINTS))),
            ("rul_s", (p, len(JOINTS))),
            ("obstruction", (p, len(JOINTS))),
        ):
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {getattr(self, name).shape}")
        if np.any(np.diff(self.episode) < 0):
            raise ValueError("episode ids must not decrease: an episode's periods are consecutive")
        self.channel_names = tuple(str(c) for c in self.channel_names)
        self.period_s = float(self.period_s)
        self.filter_n = int(self.filter_n)

    @property
    def n_periods(self) -> int:
        return int(self.x.shape[0])

    @property
    def episodes(self) -> np.ndarray:
        """The episode ids, in recording order."""
        return np.unique(self.episode)

    @property
    def life(self) -> np.ndarray:
        """Life ids per period (:func:`life_ids`)."""
        return life_ids(self.episode, self.stop)

    def select(self, episodes: np.ndarray | list[int]) -> HealthDataset:
        """The periods of the given episodes (a new data set)."""
        keep = np.isin(self.episode, np.asarray(episodes))
        if not keep.any():
            raise ValueError(f"no period belongs to episodes {list(episodes)}")
        return HealthDataset(
            self.x[keep],
            self.speed[keep],
            self.stop[keep],
            self.wear[keep],
            self.rul_s[keep],
            self.obstruction[keep],
            self.episode[keep],
            self.channel_names,
            self.period_s,
            self.filter_n,
            dict(self.meta),
        )

    def summary(self) -> str:
        """A few lines: periods, episodes, lives, wear reached, obstructed share."""
        lives = self.life
        n_lives = int(lives.max()) + 1 if (lives >= 0).any() else 0
        return (
            f"health data set: {self.n_periods} periods of {self.x.shape[1]} samples x "
            f"{self.x.shape[2]} channels ({', '.join(self.channel_names)}), "
            f"{self.episodes.size} episodes, {n_lives} lives, stop periods {int(self.stop.sum())}\n"
            f"  largest wear reached {float(self.wear.max()):.3f}, periods with largest wear "
            f">= 0.8: {int((self.wear.max(axis=1) >= 0.8).sum())}, obstructed periods "
            f"{int(self.obstruction.any(axis=1).sum())}"
        )

    def save(self, path: str | os.PathLike) -> Path:
        """Write one ``.npz`` (no pickled objects) atomically and return its path."""
        path = Path(path)
        arrays = {
            "format": np.array(FORMAT_TAG),
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "x": self.x,
            "speed": self.speed,
            "stop": self.stop,
            "wear": self.wear,
            "rul_s": self.rul_s,
            "obstruction": self.obstruction,
            "episode": self.episode,
            "channel_names": np.array(self.channel_names, dtype=np.str_),
            "period_s": np.array(self.period_s),
            "filter_n": np.array(self.filter_n, dtype=np.int64),
            "meta": np.array(json.dumps(self.meta, allow_nan=False)),
        }
        with atomic_write(path) as handle:
            np.savez_compressed(handle, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> HealthDataset:
        """Read a file written by :meth:`save`; a foreign or corrupt file raises ValueError."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no health data set file at {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                if "format" not in z.files or str(z["format"]) != FORMAT_TAG:
                    raise ValueError(
                        f"{path} is not a health data set (scara-pdm dataset --protocol "
                        "maintenance writes one)"
                    )
                if int(z["format_version"]) != FORMAT_VERSION:
                    raise ValueError(
                        f"{path} has format version {int(z['format_version'])}, this code "
                        f"reads {FORMAT_VERSION}"
                    )
                return cls(
                    x=z["x"],
                    speed=z["speed"],
                    stop=z["stop"],
                    wear=z["wear"],
                    rul_s=z["rul_s"],
                    obstruction=z["obstruction"],
                    episode=z["episode"],
                    channel_names=tuple(str(c) for c in z["channel_names"]),
                    period_s=float(z["period_s"]),
                    filter_n=int(z["filter_n"]),
                    meta=json.loads(str(z["meta"])),
                )
        except (OSError, KeyError, EOFError) as err:
            raise ValueError(f"{path} is not a readable health data set: {err}") from err


def concatenate(parts: list[HealthDataset]) -> HealthDataset:
    """Join data sets of the same channels and period; episode ids are renumbered so they
    stay apart."""
    if not parts:
        raise ValueError("concatenate needs at least one data set")
    first = parts[0]
    for p in parts[1:]:
        if p.channel_names != first.channel_names or p.period_s != first.period_s:
            raise ValueError("data sets to join must share channels and decision period")
    offset, episodes = 0, []
    for p in parts:
        episodes.append(p.episode - p.episode.min() + offset)
        offset = int(episodes[-1].max()) + 1
    return HealthDataset(
        np.concatenate([p.x for p in parts]),
        np.concatenate([p.speed for p in parts]),
        np.concatenate([p.stop for p in parts]),
        np.concatenate([p.wear for p in parts]),
        np.concatenate([p.rul_s for p in parts]),
        np.concatenate([p.obstruction for p in parts]),
        np.concatenate(episodes),
        first.channel_names,
        first.period_s,
        first.filter_n,
        dict(first.meta),
    )


__all__ = [
    "FORMAT_TAG",
    "JOINTS",
    "RUL_CAP_S",
    "RUL_FLOOR_S",
    "HealthDataset",
    "concatenate",
    "life_ids",
    "rul_labels",
]
