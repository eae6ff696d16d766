"""The robot program: a pick-and-place cycle between taught points, and the speed override.

The cycle is planned once at 100 % speed (each joint's maximum speed and acceleration). The
speed setting then time-scales it like a robot controller's override: at a setting k the
program's clock runs k times as fast, so the study's V = 3 % is k = 0.03. Changing k ramps at
``override_rate_per_s`` so the reference stays smooth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scara_gym._compiled import compiled
from scara_gym._validation import check_choice, check_instance, check_real, check_sequence
from scara_gym.program import profile as profiles
from scara_gym.program.kinematics import inverse_kinematics

TABLE_STEP_S = 2.0e-4  # resolution of the cycle's lookup table [nominal s]
JOINT_ACCEL_UNITS = ("rad/s²", "rad/s²", "m/s²", "rad/s²")  # J1..J4


@dataclass(frozen=True)
class TaughtPoint:
    """A taught work position: tool centre (x, y) [m], quill stroke at the work [m], roll [rad]."""

    x_m: float
    y_m: float
    depth_m: float
    roll_rad: float

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "depth_m", "roll_rad"):
            check_real(f"TaughtPoint.{name}", getattr(self, name))


@dataclass(frozen=True)
class ProgramParams:
    """The pick-and-place program."""

    pick: TaughtPoint = TaughtPoint(0.26, -0.25, 0.05, 0.0)
    place: TaughtPoint = TaughtPoint(-0.02, 0.26, 0.05, np.pi / 2)
    travel_depth_m: float = 0.01  # quill stroke while travelling, clear of its upper stop
    dwell_s: float = 0.15  # gripper close/open at 100 %, scaled with the speed like the moves
    max_accel: tuple[float, ...] = (40.0, 80.0, 10.0, 300.0)  # at 100 % [rad/s², m/s²]
    profile: str = "trapezoid"
    override_rate_per_s: float = 2.0  # speed-setting change per second
    #: 100 % moves each joint at this fraction of its motor's maximum speed: the headroom a
    #: robot controller keeps below the drive's speed limit for the servo's overshoot
    max_speed_fraction: float = 0.97

    def __post_init__(self) -> None:
        check_instance("ProgramParams.pick", self.pick, TaughtPoint)
        check_instance("ProgramParams.place", self.place, TaughtPoint)
        check_real("ProgramParams.travel_depth_m", self.travel_depth_m, unit="m")
        check_real("ProgramParams.dwell_s", self.dwell_s, 0.0, low_open=True, unit="s")
        check_sequence(
            "ProgramParams.max_accel",
            self.max_accel,
            len(JOINT_ACCEL_UNITS),
            0.0,
            low_open=True,
            what=f"at 100 % per joint [{', '.join(JOINT_ACCEL_UNITS)}]",
        )
        check_choice("ProgramParams.profile", self.profile, profiles.PROFILES)
        check_real(
            "ProgramParams.override_rate_per_s", self.override_rate_per_s, 0.0, low_open=True
        )
        check_real(
            "ProgramParams.max_speed_fraction", self.max_speed_fraction, 0.0, 1.0, low_open=True
        )


@dataclass
class Segment:
    name: str
    start_s: float
    duration_s: float
    q_start: np.ndarray
    delta: np.ndarray
    accel_fraction: float


class CycleProgram:
    """The cycle as segments on a nominal (100 %-speed) clock, evaluated vectorised."""

    def __init__(self, params: ProgramParams, max_speed: np.ndarray) -> None:
        """``max_speed``: each joint's speed at its motor's maximum [rad/s; m/s]."""
        self.params = params
        self.max_speed = np.asarray(max_speed, dtype=float) * params.max_speed_fraction
        max_accel = np.asarray(params.max_accel, dtype=float)
        travel = params.travel_depth_m
        above_pick = inverse_kinematics(
            params.pick.x_m, params.pick.y_m, travel, params.pick.roll_rad
        )
        at_pick = above_pick.copy()
        at_pick[2] = params.pick.depth_m
        above_place = inverse_kinematics(
            params.place.x_m, params.place.y_m, travel, params.place.roll_rad
        )
        at_place = above_place.copy()
        at_place[2] = params.place.depth_m
        route = [
            ("descend_pick", above_pick, at_pick),
            ("grip", at_pick, at_pick),
            ("lift_pick", at_pick, above_pick),
            ("transfer", above_pick, above_place),
            ("descend_place", above_place, at_place),
            ("release", at_place, at_place),
            ("lift_place", at_place, above_place),
            ("return", above_place, above_pick),
        ]
        self.segments: list[Segment] = []
        t = 0.0
        for name, a, b in route:
            delta = b - a
            if np.any(delta != 0.0):
                duration, alpha = profiles.plan_move(
                    delta, self.max_speed, max_accel, params.profile
                )
            else:
                duration, alpha = params.dwell_s, 0.5
            self.segments.append(Segment(name, t, duration, a, delta, alpha))
            t += duration
        self.home = above_pick
        self.cycle_s = t
        self._start = np.array([s.start_s for s in self.segments])
        self._end = self._start + np.array([s.duration_s for s in self.segments])
        self._duration = np.array([s.duration_s for s in self.segments])
        self._q0 = np.stack([s.q_start for s in self.segments])
        self._delta = np.stack([s.delta for s in self.segments])
        self._alpha = np.array([s.accel_fraction for s in self.segments])
        grid = np.arange(int(np.ceil(self.cycle_s / TABLE_STEP_S)) + 2) * TABLE_STEP_S
        table = np.hstack(self.evaluate_exact(grid)).T  # (12, grid): q, dq/ds, d²q/ds²
        self._table = table[:, :-1].copy()
        self._table_step = np.diff(table, axis=1)

    def segment_name(self, s_nominal: float) -> str:
        """Name of the segment the program is in at nominal time ``s_nominal``."""
        idx = int(np.searchsorted(self._end, s_nominal % self.cycle_s, side="right"))
        return self.segments[min(idx, len(self.segments) - 1)].name

    def evaluate(self, s_nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, dq/ds and d²q/ds² (4, n) at nominal times s (n,) (the cycle repeats).

        Interpolated in a table of the exact profile at ``TABLE_STEP_S`` of nominal time (far finer
        than the controller's command period at any speed setting up to 100 %).
        """
        x = np.mod(s_nominal, self.cycle_s) * (1.0 / TABLE_STEP_S)
        out = np.empty((self._table.shape[0], x.size))
        _interpolate_table(self._table, self._table_step, x, out)
        return out[0:4], out[4:8], out[8:12]

    def evaluate_exact(self, s_nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, dq/ds and d²q/ds² (n, 4) at nominal times s from the segments' profiles."""
        s = np.mod(s_nominal, self.cycle_s)
        idx = np.minimum(np.searchsorted(self._end, s, side="right"), len(self.segments) - 1)
        duration = self._duration[idx]
        u = (s - self._start[idx]) / duration
        pos, vel, acc = profiles.evaluate(u, self._alpha[idx], self.params.profile)
        delta = self._delta[idx]
        q = self._q0[idx] + delta * pos[:, None]
        dq = delta * (vel / duration)[:, None]
        ddq = delta * (acc / duration**2)[:, None]
        return q, dq, ddq


@compiled
def _interpolate_table(table, table_step, x, out):
    """out[:, n] = table[:, i] + (x[n] - i) table_step[:, i], i the integer part of x[n]."""
    for n in range(x.size):
        i = int(x[n])
        frac = x[n] - i
        for r in range(table.shape[0]):
            out[r, n] = table[r, i] + frac * table_step[r, i]


@dataclass
class Reference:
    """Servo references over one decision period (4, n) and the program's progress."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    cycles_advanced: float


@dataclass
class ProgramRunner:
    """Runs the cycle under a speed override that ramps toward its setting."""

    program: CycleProgram
    s_nominal: float = 0.0  # program clock [nominal s]
    override: float = 0.0  # current speed setting, fraction of maximum
    _dt_cache: dict = field(default_factory=dict, repr=False)

    def reset(self, override: float) -> None:
        self.s_nominal = 0.0
        self.override = override

    @property
    def cycles_done(self) -> float:
        return self.s_nominal / self.program.cycle_s

    def advance(self, target: float, n_steps: int, dt: float) -> Reference:
        """References at the next ``n_steps`` instants ``dt`` apart while the override moves to ``target``."""
        key = (n_steps, dt)
        if key not in self._dt_cache:
            self._dt_cache[key] = dt * np.arange(1, n_steps + 1)
        t = self._dt_cache[key]
        start = self.s_nominal
        change = target - self.override
        if change == 0.0:  # steady speed setting: the common case
            k = self.override
            s = start + k * t
            q, dq, ddq = self.program.evaluate(s)
            qd, qdd = dq * k, ddq * (k * k)
        else:
            rate = self.program.params.override_rate_per_s
            ramp = np.clip(change, -rate * t, rate * t)
            k = self.override + ramp
            k_dot = np.where(np.abs(change) > rate * t, np.sign(change) * rate, 0.0)
            s = start + np.cumsum(k) * dt
            q, dq, ddq = self.program.evaluate(s)
            qd, qdd = dq * k, ddq * (k * k) + dq * k_dot
            self.override = float(k[-1])
        self.s_nominal = float(s[-1])
        return Reference(
            q=q, qd=qd, qdd=qdd, cycles_advanced=(self.s_nominal - start) / self.program.cycle_s
        )
