"""The robot's mechanics in MuJoCo (stage 3 of the signal chain).

Loads the MJCF of ``scara_gym/assets``, writes the drives' reflected rotor inertia
(``armature``), friction and the servo actuators into it, and steps one decision period at a
time through ``mujoco.rollout`` so the physics loop runs in compiled code.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources

import mujoco
import numpy as np
from mujoco import rollout

from scara_gym._compiled import compiled
from scara_gym._validation import check_instance, check_real
from scara_gym.motor.current_loop import CurrentLoopParams
from scara_gym.motor.inverter import InverterParams
from scara_gym.motor.motor_bank import DriveLimitParams
from scara_gym.motor.pmsm import JointDrive, JointMotion, default_drives

N_JOINTS = 4
JOINT_NAMES = ("J1", "J2", "J3", "J4")
PAYLOAD_RANGE_KG = (0.0, 4.0)
MODEL_FILE = "scara_yk400.xml"


@dataclass(frozen=True)
class JointFriction:
    """Joint-side friction: viscous [N·m·s/rad or N·s/m] and Coulomb [N·m or N]."""

    viscous: float
    coulomb: float

    def __post_init__(self) -> None:
        check_real("JointFriction.viscous", self.viscous, 0.0)
        check_real("JointFriction.coulomb", self.coulomb, 0.0)


def default_friction() -> tuple[JointFriction, ...]:
    """Friction of gearboxes and ball screw of this class, seen at the joints."""
    return (
        JointFriction(viscous=0.6, coulomb=1.2),
        JointFriction(viscous=0.3, coulomb=0.6),
        JointFriction(viscous=15.0, coulomb=8.0),
        JointFriction(viscous=0.01, coulomb=0.08),
    )


@dataclass(frozen=True)
class RobotParams:
    """The robot's physical parameters."""

    payload_kg: float = 2.0
    friction: tuple[JointFriction, ...] = field(default_factory=default_friction)
    drives: tuple[JointDrive, ...] = field(default_factory=default_drives)
    physics_rate_hz: float = 960.0
    inverter: InverterParams = field(default_factory=InverterParams)  # the drives' DC link
    current_loop: CurrentLoopParams = field(default_factory=CurrentLoopParams)
    drive_limits: DriveLimitParams = field(default_factory=DriveLimitParams)

    def __post_init__(self) -> None:
        check_real("RobotParams.payload_kg", self.payload_kg, *PAYLOAD_RANGE_KG, unit="kg")
        check_real(
            "RobotParams.physics_rate_hz", self.physics_rate_hz, 0.0, low_open=True, unit="Hz"
        )
        for name, kind in (("friction", JointFriction), ("drives", JointDrive)):
            entries = getattr(self, name)
            if not isinstance(entries, tuple | list) or len(entries) != N_JOINTS:
                raise ValueError(
                    f"RobotParams.{name} must be a tuple of {N_JOINTS} {kind.__name__}, one per "
                    f"joint, got {entries!r}"
                )
            for j, entry in enumerate(entries):
                check_instance(f"RobotParams.{name}[{j}]", entry, kind)
        check_instance("RobotParams.inverter", self.inverter, InverterParams)
        check_instance("RobotParams.current_loop", self.current_loop, CurrentLoopParams)
        check_instance("RobotParams.drive_limits", self.drive_limits, DriveLimitParams)


def model_path() -> str:
    return str(resources.files("scara_gym") / "assets" / MODEL_FILE)


class Mechanics:
    """The MuJoCo model and data of one robot, stepped a decision period at a time."""

    STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
    # rollout resets what its control vector does not carry: external joint forces and the
    # object's pose travel with it
    CONTROL_SPEC = (
        mujoco.mjtState.mjSTATE_CTRL
        | mujoco.mjtState.mjSTATE_QFRC_APPLIED
        | mujoco.mjtState.mjSTATE_MOCAP_POS
    )

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, params: RobotParams) -> None:
        self.model = model
        self.data = data
        self.params = params
        model.opt.timestep = 1.0 / params.physics_rate_hz
        self.payload_body = model.body("payload").id
        self.obstacle_mocap = model.body_mocapid[model.body("obstacle").id]
        self.base_armature = np.array([d.reflected_inertia for d in params.drives])
        model.dof_armature[:N_JOINTS] = self.base_armature
        # The drive's current limit binds in the torque ledger (scara_gym.motor.motor_bank);
        # MuJoCo's force range is a backstop at the most the gear passes at peak current.
        self.actuator_force_limit = np.array(
            [d.peak_joint_force / d.transmission.efficiency**2 for d in params.drives]
        )
        model.actuator_forcerange[:N_JOINTS, 0] = -self.actuator_force_limit
        model.actuator_forcerange[:N_JOINTS, 1] = self.actuator_force_limit
        self._limit_up = np.array([model.actuator(f"{j}_speed_limit_up").id for j in JOINT_NAMES])
        self._limit_down = np.array(
            [model.actuator(f"{j}_speed_limit_down").id for j in JOINT_NAMES]
        )
        self.base_viscous = np.array([f.viscous for f in params.friction])
        self.base_coulomb = np.array([f.coulomb for f in params.friction])
        # the motors' own friction, reflected through the gear (the ledger counts it motor side)
        self.motor_viscous = np.array(
            [d.motor.viscous_friction_nms * d.transmission.ratio**2 for d in params.drives]
        )
        self.motor_coulomb = np.array(
            [d.motor.coulomb_friction_nm * d.transmission.ratio for d in params.drives]
        )
        self.set_friction(self.base_viscous, self.base_coulomb)
        self._payload_inertia_per_kg = (
            model.body_inertia[self.payload_body] / model.body_mass[self.payload_body]
        )
        self.set_payload(params.payload_kg)
        self._state = np.empty(mujoco.mj_stateSize(model, self.STATE_SPEC))
        self._rollout = rollout.Rollout(nthread=0)
        self._qvel_column = 1 + model.nq  # state layout: time, qpos, qvel, act, ...
        self._out_state: np.ndarray | None = None
        self._force_written = False
        self._out_sensor: np.ndarray | None = None

    def close(self) -> None:
        self._rollout.close()

    def set_payload(self, payload_kg: float) -> None:
        self.model.body_mass[self.payload_body] = payload_kg
        self.model.body_inertia[self.payload_body] = self._payload_inertia_per_kg * max(
            payload_kg, 1e-6
        )

    def set_friction(self, viscous: np.ndarray, coulomb: np.ndarray) -> None:
        """The joints' own friction (the motors' reflected friction is added to it)."""
        self.model.dof_damping[:N_JOINTS] = viscous + self.motor_viscous
        self.model.dof_frictionloss[:N_JOINTS] = coulomb + self.motor_coulomb

    def set_servo_gains(self, kp: np.ndarray, kv: np.ndarray) -> None:
        self.model.actuator_biasprm[:N_JOINTS, 1] = -kp
        self.model.actuator_biasprm[:N_JOINTS, 2] = -kv

    def set_speed_limits(
        self, speed_limit: np.ndarray, stiffness: np.ndarray, force_limit: np.ndarray
    ) -> None:
        """The drives' speed limits as one-sided brakes in MuJoCo: beyond ``speed_limit``
        (joints,) [rad/s; m/s] a force of ``stiffness`` per unit of excess speed opposes the
        motion, up to ``force_limit`` [N·m; N]."""
        m = self.model
        for ids, sign in ((self._limit_up, 1.0), (self._limit_down, -1.0)):
            m.actuator_biasprm[ids, 0] = sign * stiffness * speed_limit
            m.actuator_biasprm[ids, 2] = -stiffness
        m.actuator_forcerange[self._limit_up, 0] = -force_limit
        m.actuator_forcerange[self._limit_up, 1] = 0.0
        m.actuator_forcerange[self._limit_down, 0] = 0.0
        m.actuator_forcerange[self._limit_down, 1] = force_limit

    def place_obstacle(self, position_m: np.ndarray | None) -> None:
        """Put the workspace object at ``position_m`` (x, y, z of its centre) or park it away."""
        parked = np.array([2.0, 2.0, -1.0])
        self.data.mocap_pos[self.obstacle_mocap] = parked if position_m is None else position_m
        # Nothing else in the model collides: without the object, skip collision detection.
        if position_m is None:
            self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        else:
            self.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)

    def joint_inertia(self) -> np.ndarray:
        """Diagonal of the joint-space inertia matrix at the current configuration (incl. armature)."""
        mujoco.mj_forward(self.model, self.data)
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, full)
        return np.diag(full)[:N_JOINTS].copy()

    def gravity_force(self) -> np.ndarray:
        """Generalised gravity force on each joint at the current configuration (qfrc_bias at rest)."""
        saved = self.data.qvel.copy()
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        bias = -self.data.qfrc_bias[:N_JOINTS].copy()
        self.data.qvel[:] = saved
        mujoco.mj_forward(self.model, self.data)
        return bias

    def reset(self, qpos: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:N_JOINTS] = qpos
        mujoco.mj_forward(self.model, self.data)

    def hold_command(self, command: np.ndarray) -> None:
        """Set the servo command (actuator activation) directly, as the drive does when enabled."""
        self.data.act[:N_JOINTS] = command

    @property
    def command(self) -> np.ndarray:
        return self.data.act[:N_JOINTS].copy()

    def run(
        self, ctrl: np.ndarray, external_force: np.ndarray | None = None, again: bool = False
    ) -> None:
        """Step once per row of ``ctrl`` (n, 4) in compiled code, recording the sensors.

        ``external_force`` (n, 4): generalised force on each joint per step (an obstruction,
        the torque a drive could not give). ``again``: run the last run's stretch once more from
        the state it started from.
        """
        n, nu, nv = ctrl.shape[0], self.model.nu, self.model.nv  # the servos lead the actuators
        if self._out_state is None or self._out_state.shape[1] != n:
            self._out_state = np.empty((1, n, self._state.size))
            self._out_sensor = np.empty((1, n, self.model.nsensordata))
            self._control = np.zeros((1, n, nu + nv + 3))
        self._control[0, :, :N_JOINTS] = ctrl
        if external_force is not None or self._force_written:
            self._control[0, :, nu : nu + nv] = 0.0 if external_force is None else external_force
            self._force_written = external_force is not None
        self._control[0, :, nu + nv :] = self.data.mocap_pos[self.obstacle_mocap]
        if not again:
            mujoco.mj_getState(self.model, self.data, self._state, self.STATE_SPEC)
        self._rollout.rollout(
            [self.model],
            [self.data],
            self._state[None, :],
            self._control,
            control_spec=int(self.CONTROL_SPEC),
            skip_checks=True,
            nstep=n,
            state=self._out_state,
            sensordata=self._out_sensor,
        )
        mujoco.mj_setState(self.model, self.data, self._out_state[0, -1], self.STATE_SPEC)

    def motion(self) -> JointMotion:
        """Motion and actuator force (joints, steps) at the start of each step of the last
        :meth:`run`, with the acceleration each step applied.

        A sensor row holds the state a step started from; the state row of the same step holds
        the velocity it ended with.
        """
        j = N_JOINTS
        out = np.empty((4, j, self._out_sensor.shape[1]))  # the buffers are the next run's
        _joint_motion(
            self._out_sensor[0], self._out_state[0], self._qvel_column,
            self.params.physics_rate_hz, out,
        )  # fmt: skip
        return JointMotion(out[0], out[1], out[2], out[3])


@compiled
def _joint_motion(sensors, states, qvel_column, rate_hz, out):
    """out[0..3] (joints, steps): position, velocity, acceleration and actuator force from
    the sensor rows (position, velocity, force per joint) and the state rows' end velocity."""
    joints = out.shape[1]
    for k in range(sensors.shape[0]):
        for j in range(joints):
            qd = sensors[k, joints + j]
            out[0, j, k] = sensors[k, j]
            out[1, j, k] = qd
            out[2, j, k] = (states[k, qvel_column + j] - qd) * rate_hz
            out[3, j, k] = sensors[k, 2 * joints + j]
