"""One account of every torque between the motor's air gap and the link (stage 4 of the chain).

Per joint, motor side (rotor angle theta_m = N q, N the transmission ratio):

    T_e = J_m dw_m/dt + T_friction(w_m) + T_cogging(theta_m) + T_bearing(theta_m) + T_in

and the gear passes T_in to the link: N T_in = (F_out - F_nl) g + F_nl, where F_out is the
torque reaching the output, F_nl the joint's no-load friction (MuJoCo's ``damping`` and
``frictionloss`` of the joint: the gear's and bearings' drag, charged once, in MuJoCo) and
g = 1/eta driving the load, eta driven by it (the load-dependent mesh loss, counted once, on
the torque the gear transmits).

MuJoCo carries all of it: the rotor inertia as ``armature`` (J_m N^2), the motor's friction
reflected through the gear into the joint's damping (b_m N^2) and friction loss (c_m N), and
the periodic torques (cogging, a bearing defect's ripple) as joint forces. The drive's speed
loop cancels a periodic torque of frequency f by H = 1 / (1 + j f / f_s) (``f_s`` its
bandwidth): the cancelled part is in the current, the rest moves the robot. MuJoCo takes its
joint forces before it steps, so the uncancelled part acts at the reference angle, band
limited to what the physics step resolves (above a quarter of the physics rate it averages out
within a step and is dropped).

From MuJoCo's actuator force F the ledger gives the torque the drive asks of its motor; the
identity ``demand = inertia + friction + cogging + bearing_ripple + load`` holds sample by
sample (:class:`TorqueTerms`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym.motor.pmsm import TWO_PI, JointDrive, JointMotion

#: Cogging torque of a surface PMSM: six periods per electrical revolution.
COGGING_ORDER_PER_POLE_PAIR = 6.0
#: Below this fraction of the physics rate an uncancelled periodic torque acts fully on the
#: mechanics; it fades linearly to zero at twice this fraction (the physics step's Nyquist).
RESOLVED_FRACTION_OF_PHYSICS_RATE = 0.25


@dataclass
class TorqueTerms:
    """Motor-side torques [N·m], arrays (joints, steps); ``demand`` is their sum."""

    demand: np.ndarray  # electromagnetic torque the drive asks for
    inertia: np.ndarray  # J_m dw_m/dt
    friction: np.ndarray  # the motor's own viscous and Coulomb friction
    cogging: np.ndarray
    bearing_ripple: np.ndarray  # a worn bearing's ripple (zero without wear)
    load: np.ndarray  # T_in, what the gear takes from the rotor

    def columns(self, index: np.ndarray | slice) -> TorqueTerms:
        """The terms at some steps (column ``index``)."""
        return TorqueTerms(*(getattr(self, f)[:, index] for f in self.__dataclass_fields__))


@dataclass
class PeriodicTorque:
    """A torque periodic in the rotor angle: amplitude (joints, 1) [N·m], ``order`` periods per
    motor revolution (joints, 1), ``phase`` (joints, 1) [rad]."""

    amplitude: np.ndarray
    order: np.ndarray
    phase: np.ndarray

    def split(
        self, theta_m: np.ndarray, omega_m: np.ndarray, bandwidth_rad_s: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The torque (joints, steps) at rotor angles and speeds, and the part the speed loop of
        ``bandwidth_rad_s`` (joints, 1) cancels: A Im{e^{j(k theta + phi)} / (1 + j k w / w_s)}."""
        angle = self.order * theta_m + self.phase
        sin, cos = np.sin(angle), np.cos(angle)
        x = self.order * omega_m / bandwidth_rad_s
        total = self.amplitude * sin
        return total, self.amplitude * (sin - x * cos) / (1.0 + x * x)


class TorqueLedger:
    """The torque account of the four joints (per-joint constants as (joints, 1) columns)."""

    def __init__(
        self,
        drives: tuple[JointDrive, ...],
        physics_rate_hz: float,
        speed_loop_bandwidth_hz: float,
        joint_friction_smoothing: np.ndarray,
    ) -> None:
        def column(values) -> np.ndarray:
            return np.array(values, dtype=float)[:, None]

        m = [d.motor for d in drives]
        t = [d.transmission for d in drives]
        self.ratio = column([x.ratio for x in t])
        self._log_efficiency = np.log(column([x.efficiency for x in t]))
        self.rotor_inertia = column([x.rotor_inertia_kgm2 for x in m])
        self.armature = self.rotor_inertia * self.ratio**2
        self.motor_viscous = column([x.viscous_friction_nms for x in m])
        self.motor_coulomb = column([x.coulomb_friction_nm for x in m])
        self._motor_smoothing_gain = self.ratio / column([x.friction_smoothing_rad_s for x in m])
        self.rated_torque = column([x.rated_torque_nm for x in m])
        pole_pairs = column([x.pole_pairs for x in m])
        self.cogging = PeriodicTorque(
            amplitude=column([x.cogging_fraction for x in m]) * self.rated_torque,
            order=COGGING_ORDER_PER_POLE_PAIR * pole_pairs,
            phase=np.zeros_like(pole_pairs),
        )
        self.speed_loop_bandwidth = TWO_PI * speed_loop_bandwidth_hz
        self._resolved_rad_s = TWO_PI * RESOLVED_FRACTION_OF_PHYSICS_RATE * physics_rate_hz
        self._joint_smoothing_gain = 1.0 / np.asarray(joint_friction_smoothing, float)[:, None]

    @property
    def reflected_motor_viscous(self) -> np.ndarray:
        """The motor's viscous friction seen at the joint (joints,) [N·m·s/rad; N·s/m]."""
        return (self.motor_viscous * self.ratio**2)[:, 0]

    @property
    def reflected_motor_coulomb(self) -> np.ndarray:
        """The motor's Coulomb friction seen at the joint (joints,) [N·m; N]."""
        return (self.motor_coulomb * self.ratio)[:, 0]

    def motor_friction(self, qd: np.ndarray) -> np.ndarray:
        """Motor-side friction torque (joints, steps) [N·m] at joint speeds ``qd``."""
        return self.motor_viscous * self.ratio * qd + self.motor_coulomb * np.clip(
            self._motor_smoothing_gain * qd, -1.0, 1.0
        )

    def resolves_any(self, qd: np.ndarray, bearing: PeriodicTorque | None) -> bool:
        """Whether a periodic torque at joint speeds ``qd`` (joints, n) would reach the
        mechanics: turning (the speed loop cancels a static torque whole) and slower than
        the physics step resolves."""
        omega_m = np.abs(self.ratio * qd)
        fastest = 2.0 * self._resolved_rad_s
        return any(
            np.any((omega_m > 0.0) & (part.order * omega_m < fastest))
            for part in (self.cogging, bearing)
            if part is not None
        )

    def uncancelled_torques(
        self, q: np.ndarray, qd: np.ndarray, bearing: PeriodicTorque | None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Motor-side cogging and bearing torques (joints, steps) [N·m] the speed loop leaves
        to the mechanics, at the reference motion ``q``, ``qd`` (joints, steps) and band limited
        to the physics step; None where nothing is resolved."""
        omega_m = self.ratio * qd
        parts = []
        for part in (self.cogging, bearing):
            if part is None:
                parts.append(None)
                continue
            frequency = np.abs(part.order * omega_m)
            # a static torque (frequency 0) is cancelled whole: nothing is left of it
            weight = np.where(
                frequency > 0.0, np.clip(2.0 - frequency / self._resolved_rad_s, 0.0, 1.0), 0.0
            )
            resolved = np.flatnonzero(weight.any(axis=0))
            if not resolved.size:
                parts.append(None)
                continue
            total, cancelled = part.split(
                self.ratio * q[:, resolved], omega_m[:, resolved], self.speed_loop_bandwidth
            )
            torque = np.zeros_like(q)
            torque[:, resolved] = weight[:, resolved] * (total - cancelled)
            parts.append(torque)
        if parts[0] is None and parts[1] is None:
            return None
        return tuple(np.zeros_like(q) if p is None else p for p in parts)

    def joint_force(self, motor_torque: np.ndarray) -> np.ndarray:
        """The joint force (steps, joints) of motor-side torques (joints, steps) acting on the
        rotor, reflected through the gear (as MuJoCo's ``qfrc_applied``)."""
        return (-self.ratio * motor_torque).T

    def account(
        self,
        motion: JointMotion,
        joint_viscous: np.ndarray,
        joint_coulomb: np.ndarray,
        applied: tuple[np.ndarray, np.ndarray] | None,
        bearing: PeriodicTorque | None,
    ) -> TorqueTerms:
        """The torque terms over the steps of ``motion`` (actual motion and MuJoCo's actuator
        force); ``joint_viscous``/``joint_coulomb`` (joints,) the joint friction MuJoCo charged;
        ``applied`` the uncancelled cogging and bearing torques it was given
        (:meth:`uncancelled_torques`). A periodic term is what the drive cancels (at the actual
        angle) plus what moved the robot."""
        q, qd, qdd = motion.q, motion.qd, motion.qdd
        theta_m, omega_m = self.ratio * q, self.ratio * qd
        inertia = self.rotor_inertia * self.ratio * qdd
        friction = self.motor_friction(qd)
        _, cogging = self.cogging.split(theta_m, omega_m, self.speed_loop_bandwidth)
        if bearing is not None:
            _, bearing_ripple = bearing.split(theta_m, omega_m, self.speed_loop_bandwidth)
        else:
            bearing_ripple = np.zeros_like(q)
        # the gear's output: MuJoCo's actuator force less what it charged on the motor side
        output = motion.force - self.armature * qdd - self.ratio * friction
        if applied is not None:
            cogging = cogging + applied[0]
            bearing_ripple = bearing_ripple + applied[1]
            output = output - self.ratio * (applied[0] + applied[1])
        no_load = joint_viscous[:, None] * qd + joint_coulomb[:, None] * np.clip(
            self._joint_smoothing_gain * qd, -1.0, 1.0
        )
        transmitted = output - no_load
        power_flow = np.clip(np.sign(transmitted) * qd * self._motor_smoothing_gain, -1.0, 1.0)
        load = (transmitted * np.exp(-power_flow * self._log_efficiency) + no_load) / self.ratio
        return TorqueTerms(
            demand=inertia + friction + cogging + bearing_ripple + load,
            inertia=inertia,
            friction=friction,
            cogging=cogging,
            bearing_ripple=bearing_ripple,
            load=load,
        )
