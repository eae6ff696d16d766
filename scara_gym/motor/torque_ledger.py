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
joint forces before it steps, so both parts are evaluated once, at the reference motion the
drives interpolate (the servo tracks it to a small fraction of a ripple's period). Both parts
are band limited to what the physics step resolves: in full up to a quarter of the physics
rate, fading to nothing at half (the step's Nyquist), where a sub-step would alias them (above
it the current loop's 400 Hz and the sensors' filters take most of such a ripple anyway).

From MuJoCo's actuator force F the ledger gives the torque the drive asks of its motor; the
identity ``demand = inertia + friction + cogging + bearing_ripple + load`` holds sample by
sample (:class:`TorqueTerms`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym.motor.pmsm import TWO_PI, JointDrive, JointMotion, joint_column
from scara_gym.motor.transforms import fast_sin_cos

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
        self, theta_m: np.ndarray, omega_m: np.ndarray, weight: np.ndarray, bandwidth_rad_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The part of the torque (joints, steps) at rotor angles and speeds that the speed
        loop of ``bandwidth_rad_s`` cancels, A Im{e^{j(k theta + phi)} / (1 + j x)} with
        x = k w / w_s, and the part it leaves, A Im{j x e^{j(k theta + phi)} / (1 + j x)};
        both times ``weight`` (joints, steps)."""
        sin, cos = fast_sin_cos(self.order * theta_m + self.phase)
        x = (self.order / bandwidth_rad_s) * omega_m
        gain = (self.amplitude * weight) / (1.0 + x * x)
        cancelled = gain * (sin - x * cos)
        left = gain * x * (x * sin + cos)
        return cancelled, left


@dataclass
class PeriodicSplit:
    """Cogging and bearing torques (joints, steps) [N·m, motor side]: the part the speed loop
    cancels (in the current) and the part it leaves (to the mechanics)."""

    cogging_cancelled: np.ndarray
    cogging_left: np.ndarray
    bearing_cancelled: np.ndarray
    bearing_left: np.ndarray

    @property
    def left(self) -> np.ndarray:
        return self.cogging_left + self.bearing_left


class TorqueLedger:
    """The torque account of the four joints (per-joint constants as (joints, 1) columns)."""

    def __init__(
        self,
        drives: tuple[JointDrive, ...],
        physics_rate_hz: float,
        speed_loop_bandwidth_hz: float,
        joint_friction_smoothing: np.ndarray,
    ) -> None:
        m = [d.motor for d in drives]
        t = [d.transmission for d in drives]
        self.ratio = joint_column([x.ratio for x in t])
        self._log_efficiency = np.log(joint_column([x.efficiency for x in t]))
        self.rotor_inertia = joint_column([x.rotor_inertia_kgm2 for x in m])
        self.armature = self.rotor_inertia * self.ratio**2
        self.motor_viscous = joint_column([x.viscous_friction_nms for x in m])
        self.motor_coulomb = joint_column([x.coulomb_friction_nm for x in m])
        self._motor_smoothing_gain = self.ratio / joint_column(
            [x.friction_smoothing_rad_s for x in m]
        )
        self.rated_torque = joint_column([x.rated_torque_nm for x in m])
        pole_pairs = joint_column([x.pole_pairs for x in m])
        self.cogging = PeriodicTorque(
            amplitude=joint_column([x.cogging_fraction for x in m]) * self.rated_torque,
            order=COGGING_ORDER_PER_POLE_PAIR * pole_pairs,
            phase=np.zeros_like(pole_pairs),
        )
        self.speed_loop_bandwidth = TWO_PI * speed_loop_bandwidth_hz
        self._resolved_rad_s = TWO_PI * RESOLVED_FRACTION_OF_PHYSICS_RATE * physics_rate_hz
        self._joint_smoothing_gain = 1.0 / np.asarray(joint_friction_smoothing, float)[:, None]

    def motor_friction(self, qd: np.ndarray) -> np.ndarray:
        """Motor-side friction torque (joints, steps) [N·m] at joint speeds ``qd``."""
        return self.motor_viscous * self.ratio * qd + self.motor_coulomb * np.clip(
            self._motor_smoothing_gain * qd, -1.0, 1.0
        )

    def periodic(
        self, q: np.ndarray, qd: np.ndarray, bearing: PeriodicTorque | None
    ) -> PeriodicSplit | None:
        """Cogging and a bearing's torque (joints, steps) [N·m, motor side] at the reference
        motion ``q``, ``qd`` (joints, steps), split into what the speed loop cancels and what
        it leaves to the mechanics; None where the physics step resolves none of it."""
        theta_m, omega_m = self.ratio * q, self.ratio * qd
        cogging = self._resolved(self.cogging, theta_m, omega_m)
        ripple = self._resolved(bearing, theta_m, omega_m)
        if cogging is None and ripple is None:
            return None
        zero = (np.zeros_like(q), np.zeros_like(q))
        return PeriodicSplit(*(cogging or zero), *(ripple or zero))

    def _resolved(
        self, part: PeriodicTorque | None, theta_m: np.ndarray, omega_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """A periodic torque's cancelled and uncancelled parts (joints, steps), band limited to
        the physics step and computed over the stretch of steps where some joint resolves it; None where
        none does."""
        if part is None:
            return None
        weight = np.abs(part.order * omega_m)
        weight *= -1.0 / self._resolved_rad_s
        weight += 2.0
        np.minimum(weight, 1.0, out=weight)
        np.maximum(weight, 0.0, out=weight)
        steps = np.flatnonzero(weight.any(axis=0))
        if not steps.size:
            return None
        # the stretch from the first resolved step to the last: slices are views, and a
        # weight of zero leaves the steps between unmoved
        span = slice(steps[0], steps[-1] + 1)
        if span.start == 0 and span.stop == theta_m.shape[1]:
            return part.split(theta_m, omega_m, weight, self.speed_loop_bandwidth)
        cancelled, left = np.zeros_like(theta_m), np.zeros_like(theta_m)
        cancelled[:, span], left[:, span] = part.split(
            theta_m[:, span], omega_m[:, span], weight[:, span], self.speed_loop_bandwidth
        )
        return cancelled, left

    def joint_force(self, motor_torque: np.ndarray) -> np.ndarray:
        """The joint force (steps, joints) of motor-side torques (joints, steps) acting on the
        rotor, reflected through the gear (as MuJoCo's ``qfrc_applied``)."""
        return (-self.ratio * motor_torque).T

    def account(
        self,
        motion: JointMotion,
        joint_viscous: np.ndarray,
        joint_coulomb: np.ndarray,
        periodic: PeriodicSplit | None,
    ) -> TorqueTerms:
        """The torque terms over the steps of ``motion`` (actual motion and MuJoCo's actuator
        force); ``joint_viscous``/``joint_coulomb`` (joints,) the joint friction MuJoCo charged;
        ``periodic`` the cogging and bearing torques (:meth:`periodic`), whose uncancelled part
        MuJoCo was given. A periodic term is what the drive cancels plus what moved the robot."""
        q, qd, qdd = motion.q, motion.qd, motion.qdd
        inertia = self.rotor_inertia * self.ratio * qdd
        friction = self.motor_friction(qd)
        # the gear's output: MuJoCo's actuator force less what it charged on the motor side
        output = motion.force - self.armature * qdd - self.ratio * friction
        if periodic is None:
            cogging = bearing_ripple = np.zeros_like(q)
        else:
            cogging = periodic.cogging_cancelled + periodic.cogging_left
            bearing_ripple = periodic.bearing_cancelled + periodic.bearing_left
            output = output - self.ratio * periodic.left
        no_load = joint_viscous[:, None] * qd + joint_coulomb[:, None] * np.clip(
            self._joint_smoothing_gain * qd, -1.0, 1.0
        )
        transmitted = output - no_load
        power_flow = np.clip(np.sign(transmitted) * qd * self._motor_smoothing_gain, -1.0, 1.0)
        # the gear factor eta^(-flow) lies in [eta, 1/eta]: single precision carries it to 1e-7
        gear = np.exp((-power_flow * self._log_efficiency).astype(np.float32))
        load = (transmitted * gear + no_load) / self.ratio
        return TorqueTerms(
            demand=inertia + friction + cogging + bearing_ripple + load,
            inertia=inertia,
            friction=friction,
            cogging=cogging,
            bearing_ripple=bearing_ripple,
            load=load,
        )
