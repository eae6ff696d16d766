"""Progressive degradation: per-joint wear that grows with the mechanical work the joint does.

Wear w in [0, 1] starts after an onset (a share of the joint's life drawn per episode) and grows
in proportion to the mechanical work |tau * qdot| dt at a rate drawn per episode, so that no two
episodes fail alike and running slower wears slower. Its effects, all visible in the currents:

* gearbox aging: viscous and Coulomb friction grow by ``friction_gain`` * w;
* a bearing defect: a torque ripple periodic in the motor angle (``bearing_order`` per motor
  revolution) of amplitude ``ripple_fraction`` * w of the rated motor torque;
* demagnetisation (on the joints where it is drawn): Psi_f falls by ``demag_fraction`` * w, so
  the same torque takes more current.

The joint fails when its wear reaches ``failure_threshold``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._validation import check_pair, check_real, check_sequence
from scara_gym.mechanics.robot import N_JOINTS
from scara_gym.motor.torque_ledger import PeriodicTorque

#: Smallest wear rate multiplier: the rate is drawn log-uniformly, so it must be positive.
MIN_WEAR_RATE = 1e-9


@dataclass(frozen=True)
class WearConfig:
    """Wear process parameters; ranges are drawn per episode and joint."""

    life_work_j: tuple[float, ...] = (26000.0, 3800.0, 2000.0, 64.0)  # work [J] at rate 1 to w = 1
    rate: tuple[float, float] = (0.3, 2.5)  # log-uniform rate multiplier
    onset_fraction: tuple[float, float] = (0.0, 0.3)  # life used before wear begins
    friction_gain: float = 2.0
    ripple_fraction: float = 0.3
    bearing_order: float = 3.6
    demag_probability: float = 0.3
    demag_fraction: float = 0.25
    failure_threshold: float = 1.0

    def __post_init__(self) -> None:
        check_sequence(
            "WearConfig.life_work_j",
            self.life_work_j,
            N_JOINTS,
            0.0,
            low_open=True,
            what="work [J] per joint, J1..J4",
        )
        check_pair("WearConfig.rate", self.rate, minimum=MIN_WEAR_RATE)
        check_pair("WearConfig.onset_fraction", self.onset_fraction)
        for name in ("friction_gain", "ripple_fraction", "bearing_order"):
            check_real(f"WearConfig.{name}", getattr(self, name), 0.0)
        # Psi_f falls by demag_fraction * w: a whole loss would leave no torque constant
        check_real("WearConfig.demag_fraction", self.demag_fraction, 0.0, 1.0, high_open=True)
        check_real("WearConfig.demag_probability", self.demag_probability, 0.0, 1.0)
        check_real("WearConfig.failure_threshold", self.failure_threshold, 0.0, 1.0, low_open=True)


class WearState:
    """The wear of the four joints in one episode."""

    def __init__(self, config: WearConfig, n_joints: int) -> None:
        self.config = config
        self.n_joints = n_joints
        self.life = np.asarray(config.life_work_j, dtype=float)
        self.wear = np.zeros(n_joints)
        self.rate = np.ones(n_joints)
        self.onset_work = np.zeros(n_joints)
        self.work_done = np.zeros(n_joints)
        self.demag = np.zeros(n_joints, dtype=bool)
        self.enabled = False
        self.bearing_phase = np.zeros(n_joints)

    def draw(self, rng: np.random.Generator, enabled: bool) -> None:
        """New episode: draw rates, onsets and which joints demagnetise."""
        c = self.config
        lo, hi = np.log(c.rate[0]), np.log(c.rate[1])
        self.rate = np.exp(rng.uniform(lo, hi, self.n_joints))
        self.onset_work = rng.uniform(*c.onset_fraction, self.n_joints) * self.life
        self.demag = rng.random(self.n_joints) < c.demag_probability
        self.bearing_phase = rng.uniform(0.0, 2.0 * np.pi, self.n_joints)
        self.enabled = enabled
        self.restore()

    def restore(self) -> None:
        """Maintenance: new parts, the wear process starts again."""
        self.wear = np.zeros(self.n_joints)
        self.work_done = np.zeros(self.n_joints)

    def set(self, wear: np.ndarray) -> None:
        self.wear = np.clip(np.asarray(wear, dtype=float), 0.0, 1.0)

    def accumulate(self, work_j: np.ndarray) -> None:
        """Add one period's mechanical work per joint [J]."""
        if not self.enabled:
            return
        before = self.work_done
        self.work_done = before + work_j
        beyond = np.maximum(self.work_done - np.maximum(before, self.onset_work), 0.0)
        self.wear = np.minimum(self.wear + self.rate * beyond / self.life, 1.0)

    @property
    def failed(self) -> np.ndarray:
        return self.wear >= self.config.failure_threshold

    def friction_scale(self) -> np.ndarray:
        return 1.0 + self.config.friction_gain * self.wear

    def flux_scale(self) -> np.ndarray:
        return 1.0 - self.config.demag_fraction * self.wear * self.demag

    def bearing_torque(self, rated_torque: np.ndarray) -> PeriodicTorque | None:
        """The bearing defect's torque on each rotor (``bearing_order`` per motor revolution,
        amplitude ``ripple_fraction`` * w of ``rated_torque`` (joints, 1)), or None if no wear."""
        if not np.any(self.wear > 0.0):
            return None
        amplitude = self.config.ripple_fraction * self.wear[:, None] * rated_torque
        return PeriodicTorque(
            amplitude=amplitude,
            order=np.full_like(amplitude, self.config.bearing_order),
            phase=self.bearing_phase[:, None],
        )
