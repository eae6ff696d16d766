"""The four joint drives as one stage: torque demand, drive limits, electrical machine.

Per physics sub-step the torque ledger (:mod:`scara_gym.motor.torque_ledger`) turns MuJoCo's
motion and actuator force into the electromagnetic torque the drive asks for; the drive limits
it to the peak current and its current loops deliver it through the inverter
(:mod:`scara_gym.motor.electrical`). The drive's speed limit acts in MuJoCo itself
(:meth:`MotorBank.speed_limits`: a one-sided brake beyond the limit, in compiled code), so a
motor never runs into the speeds where its back-EMF alone would take the inverter's voltage. Where a limit binds, the torque the drive could not give is
the :attr:`DriveResult.shortfall_nm` that the environment feeds back to the mechanics, so the
torque that is left is what moves the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._compiled import compiled
from scara_gym._validation import check_real
from scara_gym.motor.current_loop import CurrentLoopParams
from scara_gym.motor.electrical import ElectricalBank, ElectricalOutput
from scara_gym.motor.inverter import InverterParams
from scara_gym.motor.pmsm import JointDrive, JointMotion, MotorOutput, joint_column
from scara_gym.motor.torque_ledger import PeriodicSplit, TorqueLedger, TorqueTerms
from scara_gym.motor.winding_faults import WindingFaultLike, winding_fault_currents


@dataclass(frozen=True)
class DriveLimitParams:
    """What the drive does at its limits besides the current limit."""

    #: beyond the drive's speed limit its torque folds back by the peak torque over this
    #: fraction of the limit; the limit is the motor's maximum speed, or this fraction below
    #: the speed where the back-EMF alone takes the inverter's voltage if that is lower
    overspeed_band: float = 0.05
    #: a load that drives a motor past this multiple of its speed limit trips the drive
    overspeed_trip: float = 1.2
    #: the drive's speed-loop bandwidth against periodic motor-side torques (cogging, bearing
    #: ripple) [Hz]: what it cancels is in the current, the rest moves the robot
    speed_loop_bandwidth_hz: float = 200.0

    def __post_init__(self) -> None:
        check_real("DriveLimitParams.overspeed_band", self.overspeed_band, 0.0, low_open=True)
        check_real("DriveLimitParams.overspeed_trip", self.overspeed_trip, 1.0, low_open=True)
        check_real(
            "DriveLimitParams.speed_loop_bandwidth_hz",
            self.speed_loop_bandwidth_hz,
            0.0,
            low_open=True,
            unit="Hz",
        )


@dataclass
class DriveResult:
    """One period of the drives, arrays (joints, steps) at the physics sub-steps."""

    terms: TorqueTerms
    i_q_demand_a: np.ndarray  # the ledger's demand as q current, before the drive's limits
    electrical: ElectricalOutput  # currents and voltages at the end of each sub-step
    theta_e_rad: np.ndarray  # at the start of each sub-step
    omega_e_rad_s: np.ndarray
    shortfall_nm: np.ndarray | None  # delivered minus demanded torque where a limit bound
    winding: dict | None = None  # a winding fault's summary (fault-loop current, imbalance)
    negative_sequence_a: np.ndarray | None = None  # its negative sequence, complex [A]

    def at_samples(self, rows: slice) -> MotorOutput:
        """The motor at the sample instants: the start of the sub-steps ``rows`` (a slice from
        1 on, stepping forward), where the current is the one the previous sub-step ended with."""
        before = slice(rows.start - 1, rows.stop and rows.stop - 1, rows.step)
        e = self.electrical
        return MotorOutput(
            torque_nm=self.terms.demand[:, rows],
            i_q_command_a=self.i_q_demand_a[:, rows],
            i_q_a=e.i_q_a[:, before],
            i_d_a=e.i_d_a[:, before],
            theta_e_rad=self.theta_e_rad[:, rows],
            omega_e_rad_s=self.omega_e_rad_s[:, rows],
            u_d_v=e.u_d_v[:, before],
            u_q_v=e.u_q_v[:, before],
            terms=self.terms.columns(rows),
            negative_sequence_a=None
            if self.negative_sequence_a is None
            else self.negative_sequence_a[:, before],
        )


class WindingFaultJoint(WindingFaultLike):
    """A winding fault as the drives read it: the model's fields and the joint it is on."""

    joint: int

    def active(self, time_s: np.ndarray) -> np.ndarray: ...


class MotorBank:
    """The joint drives of one robot: ledger, limits and electrical machine, all joints at once.

    The electrical state carries over from one period to the next; :meth:`snapshot` and
    :meth:`restore` let a period be run again.
    """

    def __init__(
        self,
        drives: tuple[JointDrive, ...],
        physics_dt: float,
        joint_friction_smoothing: np.ndarray,
        limits: DriveLimitParams | None = None,
        inverter: InverterParams | None = None,
        loop: CurrentLoopParams | None = None,
    ) -> None:
        self.drives = drives
        self.limits = limits or DriveLimitParams()
        self.ledger = TorqueLedger(
            drives, 1.0 / physics_dt, self.limits.speed_loop_bandwidth_hz, joint_friction_smoothing
        )
        self.electrical = ElectricalBank(drives, physics_dt, inverter, loop)

        m = [d.motor for d in drives]
        self.ratio = self.ledger.ratio
        self.armature = self.ledger.armature
        self.rated_torque = self.ledger.rated_torque
        self.pole_pairs = joint_column([x.pole_pairs for x in m])
        self.torque_constant = joint_column([x.torque_constant_nm_per_a for x in m])
        self.peak_current = joint_column([x.peak_current_a for x in m])
        self.max_speed = joint_column([x.max_speed_rad_s for x in m])
        self._angle_gain = self.pole_pairs * self.ratio
        self.flux_linkage = joint_column([x.flux_linkage_wb for x in m])
        self.peak_joint_force = np.array([d.peak_joint_force for d in drives])

    def speed_limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The drives' speed limits for :meth:`Mechanics.set_speed_limits`: each joint's limit
        [rad/s; m/s], the brake's stiffness beyond it and its force limit (the peak force)."""
        band = self.limits.overspeed_band
        no_load = self.electrical.voltage_limit / (self.pole_pairs * self.flux_linkage)
        motor_limit = np.minimum(self.max_speed, (1.0 - band) * no_load)[:, 0]
        joint_limit = motor_limit / self.ratio[:, 0]
        stiffness = self.peak_joint_force / (band * joint_limit)
        return joint_limit, stiffness, self.peak_joint_force

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        return self.electrical.current.copy(), self.electrical.integrator.copy()

    def restore(self, state: tuple[np.ndarray, np.ndarray]) -> None:
        self.electrical.current[:], self.electrical.integrator[:] = state

    def run(
        self,
        motion: JointMotion,
        joint_viscous: np.ndarray,
        joint_coulomb: np.ndarray,
        periodic: PeriodicSplit | None,
        flux_scale: np.ndarray,
        winding_fault: WindingFaultJoint | None = None,
        time_s: np.ndarray | None = None,
    ) -> DriveResult:
        """One period at the physics sub-steps of ``motion`` (see :meth:`TorqueLedger.account`);
        ``flux_scale`` (joints,) the plant's Psi_f relative to nominal (demagnetisation);
        ``winding_fault`` a stator fault of one motor (:mod:`scara_gym.motor.winding_faults`),
        present from its start in ``time_s`` (steps,), the sub-steps' end times [s]."""
        terms = self.ledger.account(motion, joint_viscous, joint_coulomb, periodic)
        torque_per_amp = self.torque_constant[:, 0] * np.asarray(flux_scale, dtype=float)
        (demand, reference, omega_e, theta_e), limited = _current_demand(
            terms.demand,
            np.ascontiguousarray(motion.q, dtype=float),
            np.ascontiguousarray(motion.qd, dtype=float),
            torque_per_amp,
            self.peak_current[:, 0],
            self._angle_gain[:, 0],
        )
        electrical = self.electrical.run(reference, omega_e, flux_scale)
        shortfall = None
        saturated = electrical.voltage_saturated
        if limited or saturated.any():
            shortfall = _shortfall(
                np.ascontiguousarray(saturated),
                np.ascontiguousarray(electrical.i_q_a, dtype=float),
                reference,
                demand,
                torque_per_amp,
            )
        winding = negative = None
        if winding_fault is not None and np.any(winding_fault.active(time_s)):
            deficit, negative, winding = self._winding_fault(
                winding_fault, electrical, motion.q, omega_e, flux_scale, time_s
            )
            shortfall = deficit if shortfall is None else shortfall + deficit
        return DriveResult(
            terms=terms,
            i_q_demand_a=demand,
            electrical=electrical,
            theta_e_rad=theta_e,
            omega_e_rad_s=omega_e,
            shortfall_nm=shortfall,
            winding=winding,
            negative_sequence_a=negative,
        )

    def _winding_fault(
        self,
        fault: WindingFaultJoint,
        electrical: ElectricalOutput,
        q: np.ndarray,
        omega_e: np.ndarray,
        flux_scale: np.ndarray,
        time_s: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, dict]:
        """Put ``fault`` into the delivered currents and voltages (in place); returns the torque
        it takes and its negative sequence (joints, steps) [N·m, complex A], and its summary."""
        j = fault.joint
        # the currents are those at the sub-steps' ends, where the next sub-step starts
        theta = self._angle_gain[j] * q[j]
        theta_end = np.append(theta[1:], theta[-1] + omega_e[j, -1] * self.electrical.physics_dt)
        healthy_torque = self.torque_constant[j] * flux_scale[j] * electrical.i_q_a[j]
        effect = winding_fault_currents(
            fault,
            electrical.i_d_a[j],
            electrical.i_q_a[j],
            theta_end,
            omega_e[j],
            self.drives[j].motor,
            float(flux_scale[j]),
            float(self.electrical.bandwidth[j]),
            time_s,
        )
        electrical.i_d_a[j], electrical.i_q_a[j] = effect.i_d_a, effect.i_q_a
        electrical.u_d_v[j] += effect.voltage_change_d_v
        electrical.u_q_v[j] += effect.voltage_change_q_v
        deficit = np.zeros_like(electrical.i_q_a)
        deficit[j] = effect.torque_nm - healthy_torque
        negative = np.zeros(electrical.i_q_a.shape, dtype=complex)
        negative[j] = effect.negative_sequence_a
        return deficit, negative, effect.summary()


@compiled
def _current_demand(torque, q, qd, torque_per_amp, peak_current, angle_gain):
    """The ledger's demand ``torque`` (joints, steps) as q current, the reference the current
    limit leaves of it, and the electrical speed and angle, rows (4, joints, steps); and
    whether the limit bound anywhere."""
    joints, steps = torque.shape
    out = np.empty((4, joints, steps))
    limited = False
    for j in range(joints):
        for k in range(steps):
            demand = torque[j, k] / torque_per_amp[j]
            reference = demand
            if reference > peak_current[j]:
                reference = peak_current[j]
            elif reference < -peak_current[j]:
                reference = -peak_current[j]
            limited = limited or reference != demand
            out[0, j, k], out[1, j, k] = demand, reference
            out[2, j, k], out[3, j, k] = angle_gain[j] * qd[j, k], angle_gain[j] * q[j, k]
    return out, limited


@compiled
def _shortfall(saturated, i_q, reference, demand, torque_per_amp):
    """Delivered minus demanded torque (joints, steps) [N·m]: the delivered current is the
    current loop's where the voltage saturated, else the limited reference."""
    joints, steps = demand.shape
    out = np.empty((joints, steps))
    for j in range(joints):
        for k in range(steps):
            delivered = i_q[j, k] if saturated[j, k] else reference[j, k]
            out[j, k] = (delivered - demand[j, k]) * torque_per_amp[j]
    return out
