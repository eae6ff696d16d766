"""ScaraCurrent-v0: a MuJoCo SCARA robot observed through the stator currents of its joint motors."""

from __future__ import annotations

import inspect
import os
import sys
from dataclasses import replace
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from scara_gym._validation import (
    check_choice,
    check_int,
)
from scara_gym.envs import reset_options
from scara_gym.envs.arguments import check_arguments, resolve_adc_rate
from scara_gym.envs.maintenance import (
    ACTION_MAINTAIN,
    ACTION_SLOW,
    MaintenanceConfig,
    RewardWeights,
)
from scara_gym.envs.randomization import RandomizationRanges, draw_robot
from scara_gym.faults.config import FaultConfig
from scara_gym.faults.obstruction import (
    JOINT_NAMES,
    MAX_OBSTRUCTION_PEAK_MULTIPLE,
    NO_OBSTRUCTION_INFO,
    Obstruction,
    draw_obstructions,
    joint_index,
    obstruction_limit,
    opposing_direction,
)
from scara_gym.faults.sensor_faults import SensorFault, draw_sensor_fault
from scara_gym.faults.wear import WearConfig, WearState
from scara_gym.faults.winding import WindingFault, draw_winding_fault
from scara_gym.mechanics.robot import (
    N_JOINTS,
    Mechanics,
    RobotParams,
    model_path,
)
from scara_gym.motor.drive_trips import DriveTrips
from scara_gym.motor.motor_bank import MotorBank
from scara_gym.program.cycle import CycleProgram, ProgramParams, ProgramRunner
from scara_gym.sensors.anti_alias import AntiAliasParams
from scara_gym.sensors.current_sensor import CurrentSensorBank, SensorFaultState, full_scales
from scara_gym.sensors.hall import ADCParams, HallSensorParams, RMSTransducerParams
from scara_gym.servo.drive_loops import ServoBank, ServoParams, interpolate_commands

SCENARIOS = {
    # name: (speed setting, joint with a reaction force or None)
    "S1": (0.03, None),
    "S2": (0.03, "J2"),
    "S3": (0.03, "J4"),
    "S4": (0.06, None),
    "S5": (0.06, "J2"),
    "S6": (0.06, "J4"),
}
STATE_LABELS = ("healthy", "worn", "obstructed", "maintenance")
# the study's reaction force, as a share of the joint's rated torque
SCENARIO_REACTION_FRACTION = 0.3
#: a drive torque shortfall above this fraction of the largest peak torque is fed back to
#: the mechanics (the period runs again, less the torque the drives could not give)
SHORTFALL_TOLERANCE = 0.005
#: the most times a period runs again for a shortfall (each pass applies the torque the
#: drives delivered on the last one; it settles in one or two where a limit binds briefly)
SHORTFALL_PASSES = 3
#: the torque ledger's terms in ``info["motor_torque_nm"]``
TORQUE_TERM_NAMES = ("demand", "inertia", "friction", "cogging", "bearing_ripple", "load")
CONTACT_OBSTACLE_POSITION_M = np.array([0.286, 0.137, 0.16])  # box centre, on the transfer path


class ResetNeeded(gym.error.ResetNeeded, RuntimeError):
    """``step()`` before the first ``reset()`` or after the episode ended."""


class ScaraCurrentEnv(gym.Env):
    """A four-axis SCARA doing pick-and-place, seen through its motors' stator currents.

    Each step is one decision period (``decision_period`` s, default 1 s): the program runs the
    pick-and-place cycle at the speed the action selects, the drives' servo loops and the
    MuJoCo mechanics run at ``physics_rate`` (960 Hz, an integer multiple of the ADC rate), the
    torque ledger turns the motion into each motor's torque demand, the drives' current loops
    and inverters deliver it through each PMSM's dq voltage equations at the same rate (what a
    drive cannot deliver is taken from the mechanics, which then run the period again), and the
    Hall sensors + PLC ADC sample the phase currents at ``adc_rate``.

    ## Action space
    ``Discrete(3)``: ``0`` run at the nominal speed, ``1`` slow down, ``2`` flag maintenance.
    A flag calls a technician, who arrives ``maintenance.lead_time_s`` later (0: at once); the
    robot works on meanwhile at the speed actions ``0`` and ``1`` select (a ``2`` runs it at
    the nominal speed), and further flags are ignored. On arrival the robot stops for
    ``maintenance.downtime_s``; wear is restored and obstructions and sensor faults are
    cleared; a stop of a healthy robot is a false alarm at the same cost. Actions during a
    maintenance stop are ignored.

    ## Observation space
    ``Dict``:

    * ``"currents"``: float32 (``decision_period * adc_rate``, channels) raw sensor samples of
      the last period [A]; channels per ``sensor_mode``: ``"rms"`` 4 (``J1_rms``…), ``"abc"``
      12 (``J1_a, J1_b, J1_c, …``), ``"dq"`` 8 (``J1_d, J1_q, …``); see ``channel_names``.
    * ``"speed"``: float32 (1,), the speed setting (fraction of each joint's maximum speed).
    * ``"maintenance"``: float32 (1,), remaining downtime [s].
    * with ``maintenance.lead_time_s > 0``: ``"maintenance_call"``: float32 (1,), the time
      until the called technician arrives [s] (0: none called).
    * with ``command_observation=True``: ``"command_velocity"``: float32 (samples, 4), the
      program's reference joint velocity at each ADC sample [rad/s; m/s for J3], what the
      controller commands its drives (known to it from its program, not measured). With a
      signed current (``"dq"``), the direction of each move tells friction from inertia.

    ## Reward
    ``throughput_per_cycle`` * cycles completed this step, minus ``maintenance_cost`` when a
    maintenance starts, minus ``failure_cost`` on failure; the parts are in
    ``info["reward_terms"]``. Failure (``terminated=True``) when a joint's wear reaches the
    threshold, a drive saturates its current for ``faults.overcurrent_s`` or a load drives a
    motor past 1.2 x its speed limit (:class:`~scara_gym.motor.motor_bank.DriveLimitParams`).

    ## Info (ground truth, never in the observation)
    ``state`` (a scenario name, else one of ``healthy``, ``worn``, ``obstructed``,
    ``maintenance``), ``health`` (4,) wear in [0, 1], ``obstruction`` (dict), ``sensor_fault``,
    ``winding_fault`` (None, or the fault's fields with ``fault_current_peak_a`` and
    ``negative_sequence_ratio`` over the period),
    ``cycles_done``, ``reward_terms``, ``failure_reason`` (``None``, ``"wear:J2"``,
    ``"overcurrent:J1"``, ``"overspeed:J2"``), ``maintenances``, ``false_alarms``,
    ``maintenance_call_s`` (the time until a called technician arrives [s], 0: none called),
    ``sim_time_s``, and per ADC sample
    of the period: ``sample_times_s`` (samples,), ``joint_torque`` (samples, 4) [N·m; N for J3],
    ``joint_position`` [rad; m], ``joint_velocity`` [rad/s; m/s], ``motor_current_d`` and
    ``motor_current_q`` [A] (delivered, phase amplitude), ``motor_voltage_dq`` (samples, 4, 2)
    the stator voltages the inverters apply [V, phase peak; the limit is
    ``env.motors.electrical.voltage_limit``], and ``motor_torque_nm``, the torque ledger per
    joint (a dict of (samples, 4) arrays [N·m, motor side]: ``demand`` = ``inertia`` +
    ``friction`` + ``cogging`` + ``bearing_ripple`` + ``load``, see
    :mod:`scara_gym.motor.torque_ledger`; ``electromagnetic``, what the delivered q current
    makes).

    ## Episode end
    The environment never truncates (``gym.make`` adds a ``TimeLimit``). After
    ``terminated=True`` the episode is over: ``step()`` raises :class:`ResetNeeded` (a
    ``RuntimeError`` and Gymnasium's ``ResetNeeded``) until ``reset()``, as it does before the
    first ``reset()``, instead of charging the failure again while time runs on. Gymnasium's
    and Stable-Baselines3's vector environments reset an ended episode themselves.

    ## Reset options
    ``scenario``: ``"S1"``…``"S6"``, the study's states ({no reaction force, on J2, on J4} x
    {V = 3 %, 6 %}) with every fault process off; ``payload_kg`` ([0, 4] kg); ``speed``
    (nominal speed, (0, 1]); ``obstruction``: ``{"joint": "J2", "magnitude": N·m, "onset_s": 0,
    "duration_s": inf, "kind": "reaction"|"contact"}`` (a reaction must give ``joint`` and
    ``magnitude``, a contact neither; ``kind``, ``onset_s`` and ``duration_s`` default as shown;
    magnitude in [0, 3 x the drive's peak force]:
    :data:`~scara_gym.faults.obstruction.MAX_OBSTRUCTION_PEAK_MULTIPLE`, per joint in
    :attr:`obstruction_limit`; onset finite, duration may be ``inf``); ``wear``:
    ``{"J1": 0.5, …}`` (a dict of joint name to wear in [0, 1], not a sequence); ``demag``:
    ``{"J2": 0.2, …}`` (fractional loss of Psi_f, [0, 1)); ``sensor_fault``:
    ``{"kind": "drift"|"dropout", "joint": "J1", "phase": "a", "onset_s": 0,
    "drift_rate_a_per_s": 0.01}``; ``winding_fault``: ``{"kind": "inter_turn"|"open_phase",
    "joint": "J2", "phase": "a", "shorted_fraction": 0.05, "onset_s": 0,
    "fault_resistance_ohm": 0.5}`` (a stator fault of one motor, through the electrical model:
    :mod:`scara_gym.motor.winding_faults`; ``shorted_fraction`` in (0, 1) and
    ``fault_resistance_ohm`` >= 0 for an inter-turn short only). ``seed`` is None or an integer
    >= 0. Every option is checked
    before the episode changes: an unknown option or key, a wrong kind, a non-finite or
    out-of-range number raises a ``ValueError`` naming it, and ``step()`` then needs a reset.

    ## Arguments
    ``sensor_mode`` (``"rms"``, ``"abc"``, ``"dq"``), ``adc_rate`` [Hz, (0, 100 kHz]: a PLC's
    fast analog input or a drive's current ADC; or a preset name of
    :data:`~scara_gym.sensors.hall.ADC_RATE_PRESETS`: ``"plc"`` 240 Hz (the study's, with the
    default ``physics_rate`` 960), ``"plc_fast"`` 1 kHz (needs e.g. ``physics_rate=4000``),
    ``"drive"`` 16 kHz (needs ``physics_rate=32000`` or another multiple >= 2)],
    ``physics_rate`` [Hz, (0, 200 kHz], an integer
    multiple >= 2 of ``adc_rate``], ``decision_period`` [s, (0, 3600], a whole number of ADC
    samples, and ``decision_period * physics_rate`` at most 4,000,000 physics steps],
    ``payload_kg`` ([0, 4]), ``randomize`` (spread of :class:`RandomizationRanges` per episode,
    including each sensor's gain and offset errors), ``ideal_sensor`` (every sensor error off;
    the anti-alias filter and the RMS converter's averaging stay: they are the instrument's
    physics), ``sensor`` (``"closed_loop"``, ``"open_loop"`` or a :class:`HallSensorParams`),
    ``sensor_range`` (each joint's ± full scale: ``"matched"``, the default, 1.25 x the
    joint motor's peak current, J1 ±10.3 A and J2–J4 ±5.1 A, so the 12-bit ADC's codes cover
    the currents the motor can carry with room for overshoot; ``"transducer"``, the Hall
    class's own ±``measuring_range_a`` on every joint (±19.2 A, the behaviour before the
    matched ranges); or 4 full scales > 0 A. The transducer's offset and noise, datasheet
    fractions of its nominal current, scale with the range; the ``"currents"`` bounds are
    per channel), ``anti_alias`` (:class:`~scara_gym.sensors.anti_alias.AntiAliasParams`, the
    analog low-pass in front of the ADC; default on, 2nd-order Butterworth at 0.4 x
    ``adc_rate``, -5.4 dB at Nyquist; ``AntiAliasParams(enabled=False)`` removes it),
    ``faults`` (``True`` for the default :class:`FaultConfig`, ``False`` or ``None`` for none,
    or a config; its obstruction magnitudes must stay within :attr:`obstruction_limit`),
    ``maintenance`` (:class:`MaintenanceConfig` or a dict of its fields), ``reward`` (:class:`RewardWeights`),
    ``program``, ``robot``, ``servo``, ``adc``, ``randomization`` parameter dataclasses (or
    None for the defaults), ``command_observation`` (add ``"command_velocity"`` to the
    observation), ``render_mode`` (``"rgb_array"``, ``"human"`` or None), ``width`` and
    ``height`` (integer pixels, from 1 up to the model's offscreen framebuffer, 640 x 480),
    ``camera_name`` (a camera of the model: ``"overview"``, ``"top"``).

    Arguments are checked on construction, and every parameter dataclass checks its fields
    when built: a wrong kind (a string for a number, ``1`` for a flag), a non-finite number or
    one out of range raises a ``ValueError`` (a ``TypeError`` too for a wrong kind) naming the
    parameter and its valid range. The checks never change a valid value.

    ## Version history
    * v0: the initial version: the pick-and-place cycle under a speed override; servo loops,
      PMSM drives and Hall sensors with a 12-bit ADC (``rms``, ``abc``, ``dq`` modes); wear,
      demagnetisation, reaction and contact obstructions and sensor faults; maintenance
      actions and their reward; the study's scenarios S1–S6 as reset options.
    * v0, revised with the electrical machine: dq voltage equations under PI current loops on
      an SVPWM inverter (the delivered current, the voltage margin and the torque–speed
      envelope come out of the model), one torque ledger (motor friction and cogging act on
      the mechanics, the gear's efficiency counted once, the current and speed limits bind in
      the drive and the torque they leave is what moves the robot), 100 % program speed at
      97 % of the motors' maximum; currents differ from the first v0 in every mode.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 1}

    def __init__(
        self,
        sensor_mode: str = "rms",
        adc_rate: float | str = 240.0,
        physics_rate: float = 960.0,
        decision_period: float = 1.0,
        payload_kg: float = 2.0,
        randomize: bool = False,
        ideal_sensor: bool = False,
        sensor: str | HallSensorParams = "closed_loop",
        faults: bool | FaultConfig = True,
        maintenance: MaintenanceConfig | dict | None = None,
        reward: RewardWeights | None = None,
        program: ProgramParams | None = None,
        robot: RobotParams | None = None,
        servo: ServoParams | None = None,
        adc: ADCParams | None = None,
        randomization: RandomizationRanges | None = None,
        command_observation: bool = False,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera_name: str = "overview",
        sensor_range: str | tuple[float, ...] = "matched",
        anti_alias: AntiAliasParams | None = None,
    ) -> None:
        adc_rate = resolve_adc_rate(adc_rate)  # a preset name to its rate [Hz], before any use
        sensor, faults, maintenance = check_arguments(
            sensor_mode=sensor_mode,
            adc_rate=adc_rate,
            physics_rate=physics_rate,
            decision_period=decision_period,
            payload_kg=payload_kg,
            randomize=randomize,
            ideal_sensor=ideal_sensor,
            sensor=sensor,
            faults=faults,
            maintenance=maintenance,
            reward=reward,
            program=program,
            robot=robot,
            servo=servo,
            adc=adc,
            randomization=randomization,
            command_observation=command_observation,
            render_mode=render_mode,
            render_modes=tuple(self.metadata["render_modes"]),
            sensor_range=sensor_range,
            anti_alias=anti_alias,
        )
        decimation = physics_rate / adc_rate
        samples = decision_period * adc_rate
        self.metadata = {**self.metadata, "render_fps": max(1, int(round(1.0 / decision_period)))}

        self.sensor_mode = sensor_mode
        self.adc_rate = float(adc_rate)
        self.physics_rate = float(physics_rate)
        self.decision_period = float(decision_period)
        self.samples_per_step = int(round(samples))
        self.decimation = int(round(decimation))
        self.physics_steps = self.samples_per_step * self.decimation
        self.physics_dt = 1.0 / self.physics_rate
        # the sub-steps that start at a sample instant (a slice: the samples are views)
        self._sample_rows = slice(self.decimation - 1, None, self.decimation)
        self._sample_offsets_s = (np.arange(self.samples_per_step) + 1.0) / self.adc_rate
        self._substep_ends = (np.arange(self.physics_steps) + 1.0) * self.physics_dt
        self.randomize = bool(randomize)
        self.command_observation = bool(command_observation)
        self.fault_config = FaultConfig() if faults is True else (faults or None)
        self.maintenance_config = maintenance or MaintenanceConfig()
        self.reward_weights = reward or RewardWeights()
        self.program_params = program or ProgramParams()
        self.randomization = randomization or RandomizationRanges()
        base_robot = robot or RobotParams()
        self.robot_params = replace(
            base_robot, payload_kg=payload_kg, physics_rate_hz=self.physics_rate
        )
        self.servo_params = servo or ServoParams()

        self.model = mujoco.MjModel.from_xml_path(model_path())
        # the offscreen framebuffer (<global offwidth/offheight> of the model) bounds the image
        check_int("width", width, 1, int(self.model.vis.global_.offwidth))
        check_int("height", height, 1, int(self.model.vis.global_.offheight))
        cameras = tuple(self.model.camera(i).name for i in range(self.model.ncam))
        check_choice("camera_name", camera_name, cameras)
        self.data = mujoco.MjData(self.model)
        self.mechanics = Mechanics(self.model, self.data, self.robot_params)
        max_speed = np.array([d.max_joint_speed for d in self.robot_params.drives])
        self.program = CycleProgram(self.program_params, max_speed)
        self.runner = ProgramRunner(self.program)
        self.sensors = CurrentSensorBank(
            sensor_mode,
            sensor,
            adc or ADCParams(),
            RMSTransducerParams(),
            N_JOINTS,
            1.0 / self.adc_rate,
            ideal=ideal_sensor,
            full_scale_a=full_scales(sensor_range, sensor, self.robot_params.drives),
            anti_alias=anti_alias,
        )
        self.sensor_range = (  # as given: a name, or the full scales [A]
            sensor_range if isinstance(sensor_range, str) else tuple(map(float, sensor_range))
        )
        self._fixed_unit_rng_seed = (
            0  # the sensor errors of the one unit a non-randomised robot has
        )
        self.servo = self._tune_servo()
        self._install_motors(self.robot_params.drives, 1.0)
        self.rated_joint_force = np.array(
            [
                d.motor.rated_torque_nm * d.transmission.ratio * d.transmission.efficiency
                for d in self.robot_params.drives
            ]
        )
        self.obstruction_limit = np.array([obstruction_limit(d) for d in self.robot_params.drives])
        self._check_obstruction_config()
        wear_config = (
            self.fault_config.wear if self.fault_config and self.fault_config.wear else WearConfig()
        )
        self.wear = WearState(wear_config, N_JOINTS)
        self.sensor_fault_state = SensorFaultState()

        bound = np.tile(self.sensors.bound_a, (self.samples_per_step, 1)).astype(np.float32)
        self.channel_names = self.sensors.channel_names
        self.action_space = spaces.Discrete(3)
        self.observation_space = spaces.Dict(
            {
                "currents": spaces.Box(-bound, bound, dtype=np.float32),
                "speed": spaces.Box(0.0, 1.0, (1,), np.float32),
                "maintenance": spaces.Box(
                    0.0, self.maintenance_config.downtime_s, (1,), np.float32
                ),
                **(
                    {
                        "maintenance_call": spaces.Box(
                            0.0, self.maintenance_config.lead_time_s, (1,), np.float32
                        )
                    }
                    if self.maintenance_config.lead_time_s > 0.0
                    else {}
                ),
                **(
                    {
                        "command_velocity": spaces.Box(
                            np.tile(-max_speed, (self.samples_per_step, 1)).astype(np.float32),
                            np.tile(max_speed, (self.samples_per_step, 1)).astype(np.float32),
                            dtype=np.float32,
                        )
                    }
                    if self.command_observation
                    else {}
                ),
            }
        )
        self.render_mode = render_mode
        self.width, self.height, self.camera_name = width, height, camera_name
        self._renderer = None
        self._warned_headless = False
        self._episode_ready = False
        self._episode_ended = False  # the last episode ended in a failure and no reset since

    # ----------------------------------------------------------------------------- set-up
    def _check_obstruction_config(self) -> None:
        """The drawn obstructions stay within :attr:`obstruction_limit` on every joint."""
        fc = self.fault_config
        if fc is None or fc.obstruction is None:
            return
        top = fc.obstruction.magnitude_fraction[1]
        for name in fc.obstruction.joints:
            j = joint_index(name)
            most = self.obstruction_limit[j] / self.rated_joint_force[j]
            if top > most:
                raise ValueError(
                    f"ObstructionConfig.magnitude_fraction must stay <= {most:.4g} of the rated "
                    f"force on {name} ({MAX_OBSTRUCTION_PEAK_MULTIPLE:g} x its drive's peak "
                    f"force), got {fc.obstruction.magnitude_fraction!r}"
                )

    def _tune_servo(self) -> ServoBank:
        """Gains and feedforward from the drive's nominal model of the robot at home."""
        mech = self.mechanics
        nominal = self.servo_params.nominal_payload_kg
        mech.set_payload(nominal)
        mech.reset(self.program.home)
        inertia = mech.joint_inertia()
        gravity = mech.gravity_force()
        mech.set_payload(self.robot_params.payload_kg)
        servo = ServoBank(
            self.servo_params,
            inertia,
            mech.base_viscous + mech.motor_viscous,
            mech.base_coulomb + mech.motor_coulomb,
            gravity,
        )
        mech.set_servo_gains(servo.kp, servo.kv)
        return servo

    def _install_motors(self, drives: tuple, dc_link_scale: float) -> None:
        """This robot's drives: their bank, the rotors' inertia and the speed limits in MuJoCo."""
        robot = self.robot_params
        self.motors = MotorBank(
            drives,
            self.physics_dt,
            np.asarray(self.servo_params.friction_smoothing),
            robot.drive_limits,
            replace(robot.inverter, dc_link_v=robot.inverter.dc_link_v * dc_link_scale),
            robot.current_loop,
        )
        self.model.dof_armature[:N_JOINTS] = self.motors.armature[:, 0]
        # a shortfall pass changes the joint forces by less than this: the period stands
        peak_torque = np.max(self.motors.peak_current * self.motors.torque_constant)
        self._shortfall_tolerance = SHORTFALL_TOLERANCE * peak_torque * np.max(self.motors.ratio)
        speed_limit, *brake = self.motors.speed_limits()
        self.mechanics.set_speed_limits(speed_limit, *brake)
        self.trips = DriveTrips(
            speed_limit,
            robot.drive_limits.overspeed_trip,
            self.motors.peak_current,
            self.fault_config.overcurrent_s if self.fault_config else np.inf,
            self.physics_dt,
        )

    def _draw_robot(self, payload_kg: float) -> None:
        """This episode's robot of the class: payload, friction, motor constants, DC link."""
        rng = self.np_random
        drives = self.robot_params.drives
        self.friction_scale = np.ones(N_JOINTS)
        dc_link_scale = 1.0
        if self.randomize:
            robot = draw_robot(rng, self.randomization, drives)
            payload_kg, self.friction_scale, drives = (
                robot.payload_kg,
                robot.friction_scale,
                robot.drives,
            )
            dc_link_scale = robot.dc_link_scale
        self.payload_kg = float(payload_kg)
        self.drives = drives
        self._install_motors(drives, dc_link_scale)
        self.mechanics.set_payload(self.payload_kg)
        if self.randomize:
            self.sensors.reset(rng)
        else:
            self.sensors.reset(np.random.default_rng(self._fixed_unit_rng_seed))

    # ----------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # Every option is read before anything changes: a refused reset leaves no half-reset
        # episode behind, and step() asks for a reset that succeeds.
        self._episode_ready = False
        seed = reset_options.check_seed(seed)
        options = reset_options.check_options(options)
        scenario = reset_options.read_scenario(options.get("scenario"), SCENARIOS)
        payload = (
            reset_options.read_payload(options["payload_kg"])
            if "payload_kg" in options
            else self.robot_params.payload_kg
        )
        speed = reset_options.read_speed(options["speed"]) if "speed" in options else None
        explicit = self._read_explicit_options(options)
        super().reset(seed=seed)
        rng = self.np_random
        self.scenario = scenario
        self._draw_robot(float(payload))

        nominal, slow = self.maintenance_config.nominal_speed, self.maintenance_config.slow_speed
        if self.scenario is not None:
            v, _ = SCENARIOS[self.scenario]
            nominal, slow = (
                v,
                v * self.maintenance_config.slow_speed / self.maintenance_config.nominal_speed,
            )
        if speed is not None:
            slow = speed * slow / nominal
            nominal = speed
        self.speed_levels = (float(nominal), float(slow))

        processes = self.fault_config is not None and self.scenario is None
        fc = self.fault_config
        self.wear.draw(rng, enabled=bool(processes and fc.wear is not None))
        self.obstructions: list[Obstruction] = []
        if processes and fc.obstruction is not None:
            self.obstructions = draw_obstructions(fc.obstruction, self.rated_joint_force, rng)
        self.sensor_fault: SensorFault | None = None
        if processes and fc.sensor is not None:
            self.sensor_fault = draw_sensor_fault(fc.sensor, self.sensors.n_phases, rng)
        self.flux_loss = np.zeros(N_JOINTS)
        # drawn after the other processes, so their draws are those of earlier versions
        self.winding_fault: WindingFault | None = None
        if processes and fc.winding is not None:
            self.winding_fault = draw_winding_fault(fc.winding, rng)
        if self.scenario is not None:
            _, joint = SCENARIOS[self.scenario]
            if joint is not None:
                j = joint_index(joint)
                magnitude = SCENARIO_REACTION_FRACTION * self.rated_joint_force[j]
                self.obstructions = [Obstruction("reaction", j, magnitude, 0.0, np.inf)]
        self._apply_explicit_options(*explicit)

        self.sensor_fault_state.clear()
        self.mechanics.reset(self.program.home)
        zero = np.zeros((N_JOINTS, 1))
        self.mechanics.hold_command(
            self.servo.command(self.program.home[:, None], zero, zero)[:, 0]
        )
        self.mechanics.place_obstacle(None)
        self.runner.reset(override=0.0)
        self.time_s = 0.0
        self.downtime_left_s = 0.0
        self.call_left_s = 0.0
        self.maintenance_called = False
        self.maintenances = 0
        self.false_alarms = 0
        self.trips.reset()
        self._held_direction = np.ones(N_JOINTS)
        self._episode_ready, self._episode_ended = True, False
        self._last_motor = None
        self._last_reference = (self.program.home.copy(), np.zeros(N_JOINTS))
        # One period at rest gives the first observation (the drives energised, holding home).
        obs, info = self._run_period(target_speed=0.0, terms=_zero_terms())
        return obs, info

    def _read_explicit_options(self, options: dict[str, Any]) -> tuple:
        """The fault options, checked: (obstruction, wear, demag, sensor fault, winding fault),
        None where absent."""
        ro = reset_options
        obstruction = (
            ro.read_obstruction(options["obstruction"], self.obstruction_limit)
            if "obstruction" in options
            else None
        )
        wear = (
            ro.read_joint_values("wear", options["wear"], 1.0, False) if "wear" in options else None
        )
        demag = (
            ro.read_joint_values("demag", options["demag"], 1.0, True, "(fraction of Psi_f lost)")
            if "demag" in options
            else None
        )
        sensor_fault = (
            ro.read_sensor_fault(options["sensor_fault"], self.sensors.n_phases, self.sensor_mode)
            if "sensor_fault" in options
            else None
        )
        winding_fault = (
            ro.read_winding_fault(options["winding_fault"]) if "winding_fault" in options else None
        )
        return obstruction, wear, demag, sensor_fault, winding_fault

    def _apply_explicit_options(
        self,
        obstruction: Obstruction | None,
        wear: dict[int, float] | None,
        demag: dict[int, float] | None,
        sensor_fault: SensorFault | None,
        winding_fault: WindingFault | None,
    ) -> None:
        if obstruction is not None:
            self.obstructions = [obstruction]
        if wear is not None:
            values = self.wear.wear.copy()
            for j, value in wear.items():
                values[j] = value
            self.wear.set(values)
        if demag is not None:
            for j, value in demag.items():
                self.flux_loss[j] = value
        if sensor_fault is not None:
            self.sensor_fault = sensor_fault
        if winding_fault is not None:
            self.winding_fault = winding_fault

    def step(self, action):
        if not self._episode_ready:
            if self._episode_ended:
                raise ResetNeeded(
                    "step() after the episode ended (terminated=True): call reset() before "
                    "stepping again"
                )
            raise ResetNeeded("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(
                f"action must be an integer in {{0, 1, 2}} (Discrete(3)), got {action!r}"
            )
        action = int(action)
        terms = _zero_terms()
        if self.downtime_left_s <= 0.0:
            if action == ACTION_MAINTAIN and not self.maintenance_called:
                self.maintenance_called = True
                self.call_left_s = self.maintenance_config.lead_time_s
                self._event = "maintenance_called"
            if self.maintenance_called and self.call_left_s <= 0.0:
                self.maintenance_called = False
                self._start_maintenance(terms)
        if self.downtime_left_s > 0.0:
            target = 0.0
        else:
            target = self.speed_levels[action == ACTION_SLOW]
        obs, info = self._run_period(target, terms)
        if self.downtime_left_s > 0.0:
            self.downtime_left_s = max(0.0, self.downtime_left_s - self.decision_period)
        elif self.maintenance_called:
            self.call_left_s = max(0.0, self.call_left_s - self.decision_period)
        obs["maintenance"][0] = self.downtime_left_s
        if "maintenance_call" in obs:
            obs["maintenance_call"][0] = self.call_left_s
        info["maintenance_left_s"] = self.downtime_left_s
        info["maintenance_call_s"] = self.call_left_s
        terminated = info["failure_reason"] is not None
        if terminated:
            self._episode_ready, self._episode_ended = False, True
        reward = float(sum(terms.values()))
        return obs, reward, terminated, False, info

    # ----------------------------------------------------------------------------- internals
    def _healthy(self) -> bool:
        return bool(
            np.all(self.wear.wear < self.maintenance_config.healthy_wear)
            and not any(o.active(self.time_s) for o in self.obstructions)
            and not self.sensor_fault_state.active
            and not self._winding_fault_present()
            and not np.any(self.flux_loss > 0)
        )

    def _start_maintenance(self, terms: dict[str, float]) -> None:
        if self._healthy():
            self.false_alarms += 1
            self._event = "false_alarm"
        else:
            self._event = "maintenance"
        self.maintenances += 1
        terms["maintenance"] = -self.reward_weights.maintenance_cost
        self.downtime_left_s = self.maintenance_config.downtime_s
        self.wear.restore()
        self.flux_loss[:] = 0.0
        self.obstructions = [o for o in self.obstructions if o.start_s > self.time_s]
        if self.sensor_fault is not None and self.sensor_fault.start_s <= self.time_s:
            self.sensor_fault = None
        if self._winding_fault_present():
            self.winding_fault = None  # the motor is replaced
        self.sensor_fault_state.clear()

    def _apply_faults(self) -> tuple[Obstruction | None, np.ndarray]:
        """Write this period's fault effects into the model; returns the active obstruction and Psi_f scale."""
        worn = self.wear.friction_scale()
        viscous = self.mechanics.base_viscous * self.friction_scale * worn
        coulomb = self.mechanics.base_coulomb * self.friction_scale * worn
        active = None
        contact = False
        for o in self.obstructions:
            if o.active(self.time_s):
                active = o
                contact = contact or o.kind == "contact"
        self.mechanics.set_friction(viscous, coulomb)
        self._joint_friction = (viscous, coulomb)
        self.mechanics.place_obstacle(CONTACT_OBSTACLE_POSITION_M if contact else None)
        if self.sensor_fault is not None:
            self.sensor_fault.apply(self.sensor_fault_state, self.time_s)
        flux_scale = self.wear.flux_scale() * (1.0 - self.flux_loss)
        return active, flux_scale

    def _run_period(self, target_speed: float, terms: dict[str, float]):
        obstruction, flux_scale = self._apply_faults()
        period = 1.0 / self.adc_rate
        ref = self.runner.advance(target_speed, self.samples_per_step, period)
        command = self.servo.command(ref.q, ref.qd, ref.qdd)
        mech, motors = self.mechanics, self.motors
        ctrl = self.servo.slopes(command, mech.command, period, self.decimation)
        bearing = self.wear.bearing_torque(motors.rated_torque)
        before, self._last_reference = self._last_reference, (ref.q[:, -1], ref.qd[:, -1])
        periodic = motors.ledger.periodic(*self._substep_reference(before, ref), bearing)
        external = self._reaction_force(obstruction, ref)
        if periodic is not None:
            ripple_force = motors.ledger.joint_force(periodic.left)
            external = ripple_force if external is None else external + ripple_force
        winding = (
            (self.winding_fault, self.time_s + self._substep_ends) if self.winding_fault else ()
        )
        start = motors.snapshot()
        mech.run(ctrl, external)
        motion = mech.motion()
        drive = motors.run(motion, *self._joint_friction, periodic, flux_scale, *winding)
        correction = 0.0
        for _ in range(SHORTFALL_PASSES):
            # what a drive could not give does not move the robot: the period once more, with
            # the torque the drives delivered on the last pass
            shortfall = drive.shortfall_nm
            if shortfall is None:
                break
            change = motors.ledger.joint_force(-shortfall) - correction
            if np.abs(change).max() <= self._shortfall_tolerance:
                break
            correction += change
            mech.run(ctrl, correction if external is None else external + correction, again=True)
            motors.restore(start)
            motion = mech.motion()
            drive = motors.run(motion, *self._joint_friction, periodic, flux_scale, *winding)
        out = drive.at_samples(self._sample_rows)
        now = motion.columns(self._sample_rows)
        currents = self.sensors.measure(out, self.np_random, self.sensor_fault_state)

        # the work the joint's gear and bearings do: the servo's force less the motor's own
        # friction (which MuJoCo charges at the joint, reflected through the gear)
        gear_force = now.force - motors.ratio * out.terms.friction
        work = np.abs(gear_force * now.qd).sum(axis=1) * period
        self.wear.accumulate(work)
        failure = self._check_failure(drive.i_q_demand_a, motion.qd)
        self.time_s += self.decision_period
        terms["throughput"] = self.reward_weights.throughput_per_cycle * ref.cycles_advanced
        if failure is not None:
            terms["failure"] = -self.reward_weights.failure_cost

        obs = {
            "currents": currents,
            "speed": np.array([target_speed], dtype=np.float32),
            "maintenance": np.array([self.downtime_left_s], dtype=np.float32),
        }
        if self.maintenance_config.lead_time_s > 0.0:
            obs["maintenance_call"] = np.array([self.call_left_s], dtype=np.float32)
        if self.command_observation:
            obs["command_velocity"] = ref.qd.T.astype(np.float32)
        times = self.time_s - self.decision_period + self._sample_offsets_s
        info = {
            "state": self._state_label(obstruction),
            "health": self.wear.wear.copy(),
            "obstruction": obstruction.info(self.time_s - self.decision_period)
            if obstruction
            else dict(NO_OBSTRUCTION_INFO),
            "sensor_fault": self.sensor_fault.info()
            if self.sensor_fault and self.sensor_fault_state.active
            else None,
            "winding_fault": {**self.winding_fault.info(), **drive.winding}
            if drive.winding is not None
            else None,
            "cycles_done": self.runner.cycles_done,
            "reward_terms": dict(terms),
            "failure_reason": failure,
            "maintenances": self.maintenances,
            "false_alarms": self.false_alarms,
            "maintenance_call_s": self.call_left_s,
            "event": getattr(self, "_event", None),
            "sim_time_s": self.time_s,
            "sample_times_s": times,
            "joint_torque": now.force.T,
            "joint_position": now.q.T,
            "joint_velocity": now.qd.T,
            "motor_current_d": out.i_d_a.T,
            "motor_current_q": out.i_q_a.T,
            "motor_voltage_dq": np.stack((out.u_d_v, out.u_q_v), axis=-1).transpose(1, 0, 2),
            "motor_torque_nm": {
                **{name: getattr(out.terms, name).T for name in TORQUE_TERM_NAMES},
                # what the delivered q current makes: the demand, late by the current loop
                # and short of it where a limit binds
                "electromagnetic": (out.i_q_a * motors.torque_constant * flux_scale[:, None]).T,
            },
            "payload_kg": self.payload_kg,
        }
        self._event = None
        self._last_motor, self._last_drive = out, drive
        return obs, info

    def _reaction_force(self, obstruction: Obstruction | None, ref) -> np.ndarray | None:
        """Per-physics-step joint force (n, 4) of an active reaction obstruction, else None."""
        if obstruction is None or obstruction.kind != "reaction":
            return None
        j = obstruction.joint
        direction, self._held_direction[j] = opposing_direction(ref.qd[j], self._held_direction[j])
        force = np.zeros((self.physics_steps, N_JOINTS))
        force[:, j] = -obstruction.magnitude * np.repeat(direction, self.decimation)
        return force

    def _winding_fault_present(self) -> bool:
        return self.winding_fault is not None and self.winding_fault.start_s <= self.time_s

    def _substep_reference(self, before, ref) -> tuple[np.ndarray, np.ndarray]:
        """The reference position and velocity (joints, physics steps) the drives interpolate
        between the command instants (the end of each sample's sub-steps), from ``before``,
        the last period's last (q, qd)."""
        q_before, qd_before = before
        steps = self.decimation
        return interpolate_commands(q_before, ref.q, steps), interpolate_commands(
            qd_before, ref.qd, steps
        )

    def _check_failure(self, i_q_demand: np.ndarray, qd: np.ndarray) -> str | None:
        """A drive's trip (:class:`~scara_gym.motor.drive_trips.DriveTrips`: overspeed at once,
        overcurrent after ``overcurrent_s`` at the limit) where faults are on, then worn-out
        joints. ``i_q_demand``, ``qd`` (joints, physics steps): the q current the drives were
        asked for and the joint speeds."""
        if self.fault_config is not None:
            trip = self.trips.check(i_q_demand, qd)
            if trip is not None:
                return trip
        failed = np.flatnonzero(self.wear.failed)
        if failed.size:
            return f"wear:{JOINT_NAMES[failed[0]]}"
        return None

    def _state_label(self, obstruction: Obstruction | None) -> str:
        if self.scenario is not None:
            return self.scenario
        if self.downtime_left_s > 0.0:
            return "maintenance"
        if obstruction is not None:
            return "obstructed"
        if np.any(self.wear.wear >= self.maintenance_config.healthy_wear):
            return "worn"
        return "healthy"

    # ----------------------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array' or 'human'"
            )
            return None
        if self.render_mode == "human" and not display_available():
            if not self._warned_headless:
                gym.logger.warn(
                    "render_mode='human' needs a display and none was found ($DISPLAY and "
                    "$WAYLAND_DISPLAY are unset): nothing is shown; use render_mode='rgb_array' headless"
                )
                self._warned_headless = True
            return None
        mujoco.mj_forward(self.model, self.data)
        if self.render_mode == "human":
            if self._renderer is None:
                from mujoco import viewer

                self._renderer = viewer.launch_passive(self.model, self.data)
            self._renderer.sync()
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
        self._renderer.update_scene(self.data, camera=self.camera_name)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.mechanics.close()


def check_env_kwargs(kwargs: Any, where: str) -> dict[str, Any]:
    """``kwargs`` as a dict of ScaraCurrent-v0 argument names (their values are checked when
    the environment is built); ``where`` names the table or parameter in the message."""
    if not isinstance(kwargs, dict):
        raise ValueError(f"{where} must be a table of ScaraCurrent-v0 arguments, got {kwargs!r}")
    valid = set(inspect.signature(ScaraCurrentEnv.__init__).parameters) - {"self"}
    unknown = sorted(set(kwargs) - valid)
    if unknown:
        raise ValueError(
            f"{where} has unknown ScaraCurrent-v0 arguments {unknown}; valid: {sorted(valid)}"
        )
    return kwargs


def display_available() -> bool:
    """Whether a window can be opened here (on Linux: an X11 or Wayland display is set)."""
    return sys.platform != "linux" or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


def _zero_terms() -> dict[str, float]:
    return {"throughput": 0.0, "maintenance": 0.0, "failure": 0.0}
