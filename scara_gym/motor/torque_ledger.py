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

Each account is one compiled pass over the period's (joints, steps) arrays
(:mod:`scara_gym._compiled`), in double precision throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._compiled import clip, compiled
from scara_gym.motor.pmsm import TWO_PI, JointDrive, JointMotion, joint_column
from scara_gym.motor.transforms import sin_cos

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
    motor revolution (joints, 1), ``phase`` (joints, 1) [rad].

    The speed loop of bandwidth w_s cancels the part A Im{e^{j(k theta + phi)} / (1 + j x)},
    x = k w / w_s, of it at rotor angle theta and speed w, and leaves
    A Im{j x e^{j(k theta + phi)} / (1 + j x)} (:meth:`TorqueLedger.periodic`).
    """

    amplitude: np.ndarray
    order: np.ndarray
    phase: np.ndarray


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
        self.rotor_inertia = joint_column([x.rotor_inertia_kgm2 for x in m])
        self.armature = self.rotor_inertia * self.ratio**2
        self.motor_viscous = joint_column([x.viscous_friction_nms for x in m])
        self.motor_coulomb = joint_column([x.coulomb_friction_nm for x in m])
        self.rated_torque = joint_column([x.rated_torque_nm for x in m])
        pole_pairs = joint_column([x.pole_pairs for x in m])
        self.cogging = PeriodicTorque(
            amplitude=joint_column([x.cogging_fraction for x in m]) * self.rated_torque,
            order=COGGING_ORDER_PER_POLE_PAIR * pole_pairs,
            phase=np.zeros_like(pole_pairs),
        )
        self.speed_loop_bandwidth = TWO_PI * speed_loop_bandwidth_hz
        self._resolved_rad_s = TWO_PI * RESOLVED_FRACTION_OF_PHYSICS_RATE * physics_rate_hz
        # the compiled account's per-joint constants, rows (8, joints): N, J_m N, J_m N^2,
        # b_m N, c_m, the motor's and the joint's friction smoothing gains, log eta
        motor_smoothing = joint_column([x.friction_smoothing_rad_s for x in m])
        joint_smoothing = np.asarray(joint_friction_smoothing, float)[:, None]
        efficiency = joint_column([x.efficiency for x in t])
        self._constants = np.concatenate(
            (
                self.ratio,
                self.rotor_inertia * self.ratio,
                self.armature,
                self.motor_viscous * self.ratio,
                self.motor_coulomb,
                self.ratio / motor_smoothing,
                1.0 / joint_smoothing,
                np.log(efficiency),
            ),
            axis=1,
        ).T.copy()

    def periodic(
        self, q: np.ndarray, qd: np.ndarray, bearing: PeriodicTorque | None
    ) -> PeriodicSplit | None:
        """Cogging and a bearing's torque (joints, steps) [N·m, motor side] at the reference
        motion ``q``, ``qd`` (joints, steps), split into what the speed loop cancels and what
        it leaves to the mechanics; None where the physics step resolves none of it (a part
        no joint resolves at any step is zero)."""
        c = self.cogging
        b = c if bearing is None else bearing
        split, resolved = _periodic_split(
            np.ascontiguousarray(q, dtype=float),
            np.ascontiguousarray(qd, dtype=float),
            self._constants[0],
            c.amplitude, c.order, c.phase,
            *(np.asarray(x, dtype=float) for x in (b.amplitude, b.order, b.phase)),
            bearing is not None,
            self._resolved_rad_s,
            self.speed_loop_bandwidth,
        )  # fmt: skip
        if not resolved:
            return None
        return PeriodicSplit(*split)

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
        qd = np.ascontiguousarray(motion.qd, dtype=float)
        p = periodic
        parts = (
            (qd,) * 4
            if p is None
            else (p.cogging_cancelled, p.cogging_left, p.bearing_cancelled, p.bearing_left)
        )
        terms = _account(
            qd,
            np.ascontiguousarray(motion.qdd, dtype=float),
            np.ascontiguousarray(motion.force, dtype=float),
            self._constants,
            np.asarray(joint_viscous, dtype=float),
            np.asarray(joint_coulomb, dtype=float),
            tuple(np.ascontiguousarray(x, dtype=float) for x in parts),
            p is not None,
        )
        return TorqueTerms(*terms)


@compiled
def _resolved_weight(order_omega, fade):
    """How well the physics step resolves a torque of frequency ``order_omega`` [rad/s]: 1 up
    to 1 / -``fade``, fading to 0 at twice that."""
    weight = abs(order_omega) * fade + 2.0
    weight = 1.0 if weight > 1.0 else weight
    return 0.0 if weight < 0.0 else weight


@compiled
def _periodic_part(q, qd, ratio, amplitude, order, phase, fade, bandwidth_rad_s, out, row):
    """One periodic torque (amplitude, order, phase (joints, 1)) at the rotor angles and
    speeds of ``q``, ``qd`` (joints, steps): its cancelled and left parts into ``out[row]``,
    ``out[row + 1]``, weighted by how well the physics step resolves it; returns how many
    weights are not zero. A joint where its amplitude is zero has zero parts."""
    joints, steps = q.shape
    resolved = 0
    for j in range(joints):
        a, k_order, phi = amplitude[j, 0], order[j, 0], phase[j, 0]
        speed_gain = k_order / bandwidth_rad_s
        if a == 0.0:
            for k in range(steps):
                weight = _resolved_weight(k_order * (ratio[j] * qd[j, k]), fade)
                resolved += 1 if weight != 0.0 else 0
                out[row, j, k] = out[row + 1, j, k] = 0.0
            continue
        for k in range(steps):
            omega = ratio[j] * qd[j, k]
            weight = _resolved_weight(k_order * omega, fade)
            resolved += 1 if weight != 0.0 else 0
            sin, cos = sin_cos(k_order * (ratio[j] * q[j, k]) + phi)
            x = speed_gain * omega
            gain = (a * weight) / (1.0 + x * x)
            out[row, j, k] = gain * (sin - x * cos)
            out[row + 1, j, k] = gain * x * (x * sin + cos)
    return resolved


@compiled
def _periodic_split(
    q, qd, ratio, cogging_amplitude, cogging_order, cogging_phase,
    bearing_amplitude, bearing_order, bearing_phase, with_bearing, resolved_rad_s,
    bandwidth_rad_s,
):  # fmt: skip
    """Cogging's and (``with_bearing``) a bearing's cancelled and left parts, rows
    (4, joints, steps) (zero for no bearing), and whether the physics step resolves any."""
    out = np.empty((4,) + q.shape)
    fade = -1.0 / resolved_rad_s
    resolved = _periodic_part(
        q, qd, ratio, cogging_amplitude, cogging_order, cogging_phase, fade, bandwidth_rad_s,
        out, 0,
    )  # fmt: skip
    if with_bearing:
        resolved += _periodic_part(
            q, qd, ratio, bearing_amplitude, bearing_order, bearing_phase, fade,
            bandwidth_rad_s, out, 2,
        )  # fmt: skip
    else:
        out[2:] = 0.0
    return out, resolved > 0


@compiled
def _sign(x):
    """np.sign of a float: -1, 0 or 1 (NaN stays NaN), without branches."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else (0.0 if x == 0.0 else x))


@compiled
def _sample(w, a, force, periodic, c, joint_viscous, joint_coulomb):
    """One sample's inertia, friction, cogging and bearing terms, the torque the gear
    transmits, the joint's no-load friction and the signed power flow through the gear, from
    its speed ``w``, acceleration ``a``, actuator ``force``, periodic parts (cogging cancelled
    and left, bearing cancelled and left) and the joint's constants ``c``."""
    ratio, inertia_gain, armature, viscous_gain, coulomb, motor_smoothing, joint_smoothing = c
    cogging_cancelled, cogging_left, bearing_cancelled, bearing_left = periodic
    inertia = inertia_gain * a
    friction = viscous_gain * w + coulomb * clip(motor_smoothing * w, -1.0, 1.0)
    # the gear's output: MuJoCo's actuator force less what it charged on the motor side, and
    # the uncancelled periodic torques MuJoCo was given
    output = force - armature * a - ratio * friction - ratio * (cogging_left + bearing_left)
    no_load = joint_viscous * w + joint_coulomb * clip(joint_smoothing * w, -1.0, 1.0)
    transmitted = output - no_load
    flow = clip(_sign(transmitted) * w * motor_smoothing, -1.0, 1.0)
    cogging, bearing = cogging_cancelled + cogging_left, bearing_cancelled + bearing_left
    return inertia, friction, cogging, bearing, transmitted, no_load, flow


@compiled
def _account(qd, qdd, force, constants, joint_viscous, joint_coulomb, periodic, with_periodic):
    """The torque terms (demand, inertia, friction, cogging, bearing ripple, load) as rows
    (6, joints, steps) of :meth:`TorqueLedger.account`; ``constants`` its rows (8, joints),
    ``periodic`` the four arrays of a :class:`PeriodicSplit` (``with_periodic``).

    The gear factor eta^(-flow) is one of two constants where the flow is full either way
    (in vector instructions); the samples of a partial flow take the C library's exp after."""
    joints, steps = qd.shape
    out = np.empty((6, joints, steps))
    # per sample: the flow, the transmitted torque, the no-load friction, the other terms' sum
    kept = np.empty((4, steps))
    p0, p1, p2, p3 = periodic
    for j in range(joints):
        c = (
            constants[0, j], constants[1, j], constants[2, j], constants[3, j],
            constants[4, j], constants[5, j], constants[6, j],
        )  # fmt: skip
        ratio, log_efficiency = constants[0, j], constants[7, j]
        jv, jc = joint_viscous[j], joint_coulomb[j]
        driving, driven = np.exp(-1.0 * log_efficiency), np.exp(1.0 * log_efficiency)
        partial = 0
        for k in range(steps):
            parts = (p0[j, k], p1[j, k], p2[j, k], p3[j, k]) if with_periodic else (0.0,) * 4
            inertia, friction, cogging, bearing, transmitted, no_load, flow = _sample(
                qd[j, k], qdd[j, k], force[j, k], parts, c, jv, jc
            )
            gear = driving if flow == 1.0 else driven
            partial += 0 if abs(flow) == 1.0 else 1
            load = (transmitted * gear + no_load) / ratio
            others = inertia + friction + cogging + bearing
            out[0, j, k] = others + load
            out[1, j, k], out[2, j, k], out[3, j, k] = inertia, friction, cogging
            out[4, j, k], out[5, j, k] = bearing, load
            kept[0, k], kept[1, k], kept[2, k], kept[3, k] = flow, transmitted, no_load, others
        for k in range(steps if partial else 0):
            flow = kept[0, k]
            if abs(flow) != 1.0:
                gear = np.exp(-flow * log_efficiency)
                load = (kept[1, k] * gear + kept[2, k]) / ratio
                out[0, j, k], out[5, j, k] = kept[3, k] + load, load
    return out
