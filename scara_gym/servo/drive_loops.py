"""The drives' position and velocity loops (stage 2 of the signal chain).

Each joint's servo is a PD loop on position and velocity error with model-based feedforward
(inertia, nominal friction, gravity on the quill), as a servo drive's cascaded loops are tuned.
It runs inside MuJoCo as an affine actuator, force = act - kp*q - kv*qdot, so the loop closes
at the physics rate in compiled code. The command act = kp*q_ref + kv*qdot_ref + feedforward is
computed at the controller's command instants (one per ADC sample) and interpolated linearly
in between, as drives interpolate cyclic position commands: the actuator integrates its
``ctrl``, which carries the command's slope. The force is limited to what the motor's peak
current can produce.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._compiled import clip, compiled
from scara_gym._validation import check_real, check_sequence

N_SERVOS = 4  # one per joint, J1..J4


@dataclass(frozen=True)
class ServoParams:
    """Gains as closed-loop bandwidths; feedforward uses the drive's nominal model of the robot."""

    position_bandwidth_hz: tuple[float, ...] = (8.0, 10.0, 15.0, 15.0)
    damping_ratio: float = 1.0
    nominal_payload_kg: float = 2.0  # the payload the feedforward is tuned for
    friction_smoothing: tuple[float, ...] = (0.02, 0.02, 0.002, 0.05)  # joint speed of sign change

    def __post_init__(self) -> None:
        for name in ("position_bandwidth_hz", "friction_smoothing"):
            check_sequence(
                f"ServoParams.{name}",
                getattr(self, name),
                N_SERVOS,
                0.0,
                low_open=True,
                what="one per joint",
            )
        check_real("ServoParams.damping_ratio", self.damping_ratio, 0.0, low_open=True)
        check_real("ServoParams.nominal_payload_kg", self.nominal_payload_kg, 0.0, unit="kg")


class ServoBank:
    """Gains and feedforward of the four joint servos."""

    def __init__(
        self,
        params: ServoParams,
        inertia: np.ndarray,
        viscous: np.ndarray,
        coulomb: np.ndarray,
        gravity_force: np.ndarray,
    ) -> None:
        """``inertia``: joint-side inertia estimates [kg·m², kg]; ``gravity_force``: nominal force
        gravity exerts on each joint (only the quill's is non-zero) [N·m, N]."""
        omega = 2.0 * np.pi * np.asarray(params.position_bandwidth_hz)
        self.kp = inertia * omega**2
        self.kv = 2.0 * params.damping_ratio * inertia * omega
        # per joint: command = kp q + (kv + b) qd + J qdd + c clip(qd / smoothing) - gravity
        self._gains = tuple(
            np.ascontiguousarray(g, dtype=float)
            for g in (
                self.kp,
                self.kv + viscous,
                inertia,
                coulomb,
                1.0 / np.asarray(params.friction_smoothing),
                gravity_force,
            )
        )

    def command(self, q_ref: np.ndarray, qd_ref: np.ndarray, qdd_ref: np.ndarray) -> np.ndarray:
        """The drive command (4, n) [N·m; N] for references (4, n) at command instants:
        kp q + (kv + b) qd + J qdd + c clip(qd / smoothing, -1, 1) - gravity."""
        out = np.empty_like(q_ref)
        _command(*self._gains, q_ref, qd_ref, qdd_ref, out)
        return out

    @staticmethod
    def slopes(command: np.ndarray, current: np.ndarray, period_s: float, steps: int) -> np.ndarray:
        """Actuator ``ctrl`` per physics step (n * steps, 4): the slope that carries the command
        from ``current`` (4,) through each of the n commands (4, n), one command period apart."""
        out = np.empty((command.shape[1] * steps, command.shape[0]))
        _slopes(command, np.ascontiguousarray(current, dtype=float), 1.0 / period_s, steps, out)
        return out


@compiled
def _command(kp, kv, inertia, coulomb, inv_smoothing, gravity, q, qd, qdd, out):
    for j in range(q.shape[0]):
        for i in range(q.shape[1]):
            friction = clip(qd[j, i] * inv_smoothing[j], -1.0, 1.0)
            out[j, i] = (
                kp[j] * q[j, i]
                + kv[j] * qd[j, i]
                + inertia[j] * qdd[j, i]
                + coulomb[j] * friction
                - gravity[j]
            )


@compiled
def _slopes(command, current, rate, steps, out):
    for j in range(command.shape[0]):
        before = current[j]
        for i in range(command.shape[1]):
            slope = (command[j, i] - before) * rate
            for f in range(steps):
                out[i * steps + f, j] = slope
            before = command[j, i]


def interpolate_commands(before: np.ndarray, knots: np.ndarray, steps: int) -> np.ndarray:
    """Values (joints, n * steps) at the end of each physics step as a drive interpolates them
    linearly from ``before`` (joints,) through the n command instants ``knots`` (joints, n),
    ``steps`` physics steps apart."""
    out = np.empty((knots.shape[0], knots.shape[1] * steps))
    _interpolate(np.ascontiguousarray(before, dtype=float), knots, steps, out)
    return out


@compiled
def _interpolate(before, knots, steps, out):
    joints, n = knots.shape
    for j in range(joints):
        start = before[j]
        for i in range(n):
            change = knots[j, i] - start
            for f in range(steps):
                out[j, i * steps + f] = start + change * ((f + 1.0) / steps)
            start = knots[j, i]
