"""The rat robot's digital twin: the MJCF model stepped one servo tick at a time.

One tick = `n_substeps` physics steps. The servo model (README "Servo model"):
  * the commanded angle is clipped to the servo range (+-pi/2);
  * a hobby servo cannot follow a jump: its internal set point slews towards the command at
    `servo_speed_rad_s` (default 0.1 s per 60 deg), evaluated per physics substep;
  * an optional dead band (`deadband_rad`): command changes smaller than it are ignored;
  * the set point drives a MuJoCo position actuator (stiffness kp, back-EMF damping kv, torque
    limit +-0.4 N m, reflected rotor inertia as joint armature), all in rat.xml;
  * `TwinParams` (mujoco_twin/params.py) overrides the servo's numbers, adds a command latency
    and a torque limit falling with speed, and scales mass, centre of mass, friction and the
    IMU's errors, and switches the legs' collision volumes (legacy or realistic). The default,
    TwinParams.legacy(), leaves the model exactly as rat.xml.
"""

from __future__ import annotations

import math
import pathlib
from collections import deque
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from mujoco import rollout

from mujoco_twin.imu import ImuModel, ImuSpec
from mujoco_twin.names import (
    ACTUATOR_NAMES,
    DEFAULT_CONTACT_THRESHOLD,
    FOOT_NAMES,
    SCENES,
    SERVO_LIMIT_RAD,
)
from mujoco_twin.params import TwinParams
from mujoco_twin.rat_model import REAL_HIP_RANGE

HERE = pathlib.Path(__file__).resolve().parent

HOME_KEY = "home"


def scene_path(name: str) -> pathlib.Path:
    """Path of the scene MJCF for a terrain name (one of SCENES)."""
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r}; choose one of {', '.join(SCENES)}")
    return HERE / f"scene_{name}.xml"


def load_model(name: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(scene_path(name)))


def substeps_per_tick(tick_hz: float, timestep: float) -> int:
    """Physics steps per servo tick. A tick must be a whole number of physics steps (the
    servo targets change only between ticks); otherwise ValueError naming the rates that
    work."""
    if not tick_hz > 0:
        raise ValueError(f"tick rate must be positive, got {tick_hz:g} Hz")
    tick_s = 1.0 / tick_hz
    n = round(tick_s / timestep)
    if n >= 1 and abs(n * timestep - tick_s) <= 1e-9 * tick_s:
        return n
    physics_hz = 1.0 / timestep
    steps = physics_hz / tick_hz
    near = sorted({max(1, int(steps)), int(steps) + 1})
    options = " or ".join(f"{physics_hz / k:.4g} Hz ({k} steps)" for k in near)
    raise ValueError(
        f"tick rate {tick_hz:g} Hz: a tick must be a whole number of the twin's physics "
        f"steps of {timestep * 1e3:.4g} ms ({physics_hz:.4g} Hz), and {physics_hz:.4g}/"
        f"{tick_hz:g} = {steps:.4g} is not whole. Tick rates that work are "
        f"{physics_hz:.4g}/k Hz: near this one {options}; the robot's is 60 Hz"
    )


def check_tick_hz(tick_hz: float, scene: str = "plane") -> int:
    """substeps_per_tick at the scene's own physics timestep (what Twin(scene, tick_hz) will
    use): lets a CLI refuse a tick rate before it builds anything."""
    return substeps_per_tick(tick_hz, float(load_model(scene).opt.timestep))


#: what mujoco.rollout restores before a tick's substeps (the state mj_step integrates) and
#: what it sets at each substep: every user input, not only the actuators' set points, since
#: rollout resets the inputs it is not given (applied forces -- the SITL's test stand --,
#: mocap poses, active equalities) to the model's defaults
_ROLLOUT_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
_ROLLOUT_CONTROL = int(mujoco.mjtState.mjSTATE_USER)


@dataclass
class SensorSample:
    """One tick's sensor reading (IMU in the imu site frame; quat w, x, y, z in world)."""

    t: float
    acc: np.ndarray  # (3,) m/s^2, specific force (reads +g upwards when at rest)
    gyro: np.ndarray  # (3,) rad/s
    vel: np.ndarray  # (3,) m/s, trunk-frame linear velocity
    quat: np.ndarray  # (4,) orientation of the trunk
    foot_force: np.ndarray  # (4,) N, normal force at each foot tip (FL, FR, RL, RR)
    contact: np.ndarray  # (4,) bool, foot_force > contact threshold
    #: with an IMU model (Twin(imu=...)): the driver's tick sample, the mean of the tick's
    #: substep readings (sensor frame, with noise, bias, scale error, saturation); else None
    imu_acc: np.ndarray | None = None
    imu_gyro: np.ndarray | None = None


@dataclass
class TickBlock:
    """SensorSample's fields for several ticks, one row per tick (Twin.step_ticks)."""

    t: np.ndarray  # (k,)
    acc: np.ndarray  # (k, 3)
    gyro: np.ndarray  # (k, 3)
    vel: np.ndarray  # (k, 3)
    quat: np.ndarray  # (k, 4)
    foot_force: np.ndarray  # (k, 4)
    contact: np.ndarray  # (k, 4) bool
    imu_acc: np.ndarray | None = None  # (k, 3)
    imu_gyro: np.ndarray | None = None


class Twin:
    """The twin of one scene. Not thread safe; one instance per worker."""

    def __init__(
        self,
        scene: str = "plane",
        tick_hz: float = 60.0,
        *,
        servo_speed_rad_s: float | None = None,
        contact_threshold_n: float = DEFAULT_CONTACT_THRESHOLD,
        deadband_rad: float | None = None,
        timestep: float | None = None,
        imu: ImuSpec | None = None,
        params: TwinParams | None = None,
    ) -> None:
        """`servo_speed_rad_s` and `deadband_rad`, when given, override `params.servo`'s."""
        params = params if params is not None else TwinParams()
        if servo_speed_rad_s is not None:
            if servo_speed_rad_s <= 0:
                raise ValueError(f"servo_speed_rad_s must be positive, got {servo_speed_rad_s}")
            params = replace(params, servo=replace(params.servo, speed_rad_s=servo_speed_rad_s))
        if deadband_rad is not None:
            params = replace(params, servo=replace(params.servo, deadband_rad=deadband_rad))
        self.scene = scene
        self.tick_hz = float(tick_hz)
        self.model = load_model(scene)
        dt = float(timestep) if timestep is not None else float(self.model.opt.timestep)
        try:
            n = substeps_per_tick(self.tick_hz, dt)
        except ValueError as exc:  # in code, another physics step is an option too
            raise ValueError(f"{exc} (or pass timestep=1/(k*tick_hz))") from None
        tick_s = 1.0 / self.tick_hz
        self.n_substeps = n
        self.model.opt.timestep = tick_s / n  # exact, so n steps are exactly one tick
        self.data = mujoco.MjData(self.model)
        self.contact_threshold_n = float(contact_threshold_n)

        m = self.model
        names = tuple(m.actuator(i).name for i in range(m.nu))
        if names != ACTUATOR_NAMES:
            raise RuntimeError(f"model actuators {names} != {ACTUATOR_NAMES}")
        self._servo_qadr = np.array(
            [m.jnt_qposadr[m.actuator_trnid[i, 0]] for i in range(m.nu)], dtype=np.intp
        )
        self._servo_dadr = np.array(
            [m.jnt_dofadr[m.actuator_trnid[i, 0]] for i in range(m.nu)], dtype=np.intp
        )
        # the robot: the free-jointed trunk and its subtree (not the terrain)
        self._trunk = m.body("trunk").id
        self._robot_bodies = np.flatnonzero(m.body_rootid == self._trunk)
        free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        self._free_qadr = int(m.jnt_qposadr[free[0]])
        self._free_dadr = int(m.jnt_dofadr[free[0]])
        # the compiled numbers TwinParams scale from (set_params starts from these every time)
        self._base = {
            "body_mass": m.body_mass.copy(),
            "body_inertia": m.body_inertia.copy(),
            "body_ipos": m.body_ipos.copy(),
            "geom_friction": m.geom_friction.copy(),
            "dof_damping": m.dof_damping.copy(),
            "geom_contype": m.geom_contype.copy(),
            "geom_conaffinity": m.geom_conaffinity.copy(),
            "jnt_range": m.jnt_range.copy(),
        }
        # the two leg geometries (TwinParams.legs): the colliding geoms of each, its foot
        # geoms (what the foot sensors see) and its touch sensors
        parts = {
            "legacy": ("upper", "lower", "tip"),
            "realistic": ("thigh", "shin", "knee", "sole"),
        }
        self._leg_geoms = {
            k: np.array([m.geom(f"{f}_{p}").id for f in FOOT_NAMES for p in v], dtype=np.intp)
            for k, v in parts.items()
        }
        self._foot_geoms = {
            "legacy": np.array([m.geom(f"{f}_tip").id for f in FOOT_NAMES], dtype=np.intp),
            "realistic": np.array([m.geom(f"{f}_sole").id for f in FOOT_NAMES], dtype=np.intp),
        }
        self._hip_jnt = np.array([m.joint(f"{f}_hip").id for f in FOOT_NAMES], dtype=np.intp)
        self._collide = (
            int(m.geom_contype[self._foot_geoms["legacy"][0]]),
            int(m.geom_conaffinity[self._foot_geoms["legacy"][0]]),
        )
        hinge = mujoco.mjtJoint.mjJNT_HINGE
        self._leg_qadr = np.array(
            [m.jnt_qposadr[j] for j in range(m.njnt) if m.jnt_type[j] == hinge], dtype=np.intp
        )

        def sensor_slice(name: str) -> slice:
            s = m.sensor(name)
            return slice(int(s.adr[0]), int(s.adr[0] + s.dim[0]))

        self._s_acc = sensor_slice("imu_acc")
        self._s_gyro = sensor_slice("imu_gyro")
        # acc then gyro, adjacent in sensordata: one copy per substep
        if self._s_gyro.start != self._s_acc.stop:
            raise RuntimeError("imu_acc and imu_gyro must be consecutive in the model")
        self._s_imu6 = slice(self._s_acc.start, self._s_gyro.stop)
        self._s_vel = sensor_slice("imu_vel")
        self._s_quat = sensor_slice("imu_quat")
        self._s_touch_of: dict[str, slice] = {}
        for legs, prefix in (("legacy", "touch"), ("realistic", "sole")):
            touch = [int(m.sensor(f"{prefix}_{f}").adr[0]) for f in FOOT_NAMES]
            if touch != list(range(touch[0], touch[0] + 4)):
                raise RuntimeError(f"{prefix} sensors must be consecutive in the model")
            self._s_touch_of[legs] = slice(touch[0], touch[0] + 4)
        self._s_touch = self._s_touch_of["legacy"]
        self._imu = m.site("imu").id
        self._tips = self._foot_geoms["legacy"]
        self.end_mark_x = float(m.site("end_mark").pos[0])
        self._key = m.key(HOME_KEY).id

        #: the IMU error model (None: only the exact acc/gyro of read_sample)
        self._imu_base = imu
        self.imu: ImuModel | None = None
        self._imu_exact = np.zeros((n, 6))  # exact readings of the last tick's substeps
        self._imu_tick: np.ndarray | None = None  # their noisy samples, (n, 6)
        self._target = np.zeros(m.nu)
        self._ctrl = np.zeros(m.nu)
        self._pending: deque[np.ndarray] = deque()  # commands in flight (latency)
        # a tick's substeps run in one mujoco.rollout call (the loop in C, bit for bit the
        # mj_step loop it replaces): its buffers, allocated once
        self._rollout = rollout.Rollout(nthread=0)  # nthread 0: on the calling thread
        n_state = mujoco.mj_stateSize(m, _ROLLOUT_STATE)
        self._roll_state0 = np.zeros((1, n_state))
        self._roll_states = np.zeros((1, n, n_state))
        self._roll_sensors = np.zeros((1, n, m.nsensordata))
        # the user inputs of every substep: now's, with the substep's set points (ctrl first)
        self._roll_inputs = np.zeros((1, n, mujoco.mj_stateSize(m, _ROLLOUT_CONTROL)))
        self._block_bufs: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._mass_applied = (1.0, 0.0)
        self.params = params
        self.set_params(params)
        self.reset()

    # -- parameters --------------------------------------------------------------------------
    def set_params(self, params: TwinParams) -> None:
        """Apply `params` (every field, from the compiled model's numbers, so the previous
        sample leaves nothing behind). Model fields change at once; the start heading, the
        IMU's turn-on draws and the latency queue at the next reset."""
        m = self.model
        sv = params.servo
        self.params = params
        self.servo_speed_rad_s = float(sv.speed_rad_s)
        self.deadband_rad = float(sv.deadband_rad)
        self.latency_ticks = int(sv.latency_ticks)
        n = self.n_substeps
        # per-substep slew limits, 1..n times the per-step maximum, shape (n, 1)
        self._slew = (np.arange(1, n + 1) * self.servo_speed_rad_s * m.opt.timestep)[:, None]
        m.actuator_gainprm[:, 0] = sv.kp
        m.actuator_biasprm[:, 1] = -sv.kp
        m.actuator_biasprm[:, 2] = -sv.kv
        m.actuator_forcerange[:, 0] = -sv.stall_torque_nm
        m.actuator_forcerange[:, 1] = sv.stall_torque_nm
        # Torque falling with speed, a DC motor at full voltage: tau = clip(kp*err, +-stall)
        # - (stall / no_load) * omega. The actuator clips kp*err - kv*omega; the back-EMF term
        # outside the clip is joint damping (README "Torque falling with speed"): no Python.
        m.dof_damping[:] = self._base["dof_damping"]
        if sv.no_load_speed_rad_s is not None:
            m.dof_damping[self._servo_dadr] += sv.stall_torque_nm / sv.no_load_speed_rad_s
        np.multiply(self._base["geom_friction"], params.friction_scale, out=m.geom_friction)
        self._apply_legs(params.legs)
        mass = (float(params.mass_scale), float(params.com_shift_x_m))
        if mass != self._mass_applied:
            b, rb = self._base, self._robot_bodies
            m.body_mass[:] = b["body_mass"]
            m.body_inertia[:] = b["body_inertia"]
            m.body_ipos[:] = b["body_ipos"]
            m.body_mass[rb] *= mass[0]
            m.body_inertia[rb] *= mass[0]
            m.body_ipos[self._trunk, 0] += mass[1]
            mujoco.mj_setConst(m, self.data)  # subtree masses, inverse weights, ...
            self._mass_applied = mass
        if self._imu_base is not None:
            spec = params.imu_spec(self._imu_base)
            if self.imu is None or self.imu.spec != spec:
                self.imu = ImuModel(spec, 1.0 / m.opt.timestep)

    def leg_geoms(self, legs: str | None = None) -> np.ndarray:
        """The leg geoms of `legs` (None: the active TwinParams.legs) that collide when it is
        active: what a render of that twin should show (rat_hil/sim/render.py)."""
        return self._leg_geoms[self.params.legs if legs is None else legs].copy()

    def _apply_legs(self, legs: str) -> None:
        """Switch the leg collision volumes, hip stops and foot sensors to `legs`."""
        m, b = self.model, self._base
        m.geom_contype[:] = b["geom_contype"]
        m.geom_conaffinity[:] = b["geom_conaffinity"]
        m.jnt_range[:] = b["jnt_range"]
        if legs != "legacy":
            off, on = self._leg_geoms["legacy"], self._leg_geoms[legs]
            m.geom_contype[off] = m.geom_conaffinity[off] = 0
            m.geom_contype[on], m.geom_conaffinity[on] = self._collide
            m.jnt_range[self._hip_jnt] = (-REAL_HIP_RANGE, REAL_HIP_RANGE)
        self._tips = self._foot_geoms[legs]
        self._s_touch = self._s_touch_of[legs]

    @property
    def foot_geoms(self) -> np.ndarray:
        """Ids of the geoms whose ground contacts the foot sensors read (one per foot)."""
        return self._tips.copy()

    # -- episode -----------------------------------------------------------------------------
    def reset(self, seed: int | None = None, *, noise: float = 0.0) -> None:
        """Put the robot at the origin in the settled neutral standing pose (keyframe "home").

        The keyframe is the state after 2 s of standing at zero targets on the plane, so the
        robot starts in static equilibrium (no settling needed); all scenes start on flat
        floor. With noise > 0 every leg joint angle gets a uniform offset in [-noise, noise]
        rad drawn from `seed` (deterministic for a seed), and the trunk is raised if that put a
        foot tip into the floor. Servo set points and targets are 0.
        """
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, self._key)
        self._target[:] = 0.0
        self._ctrl[:] = 0.0
        if noise > 0.0:
            rng = np.random.default_rng(seed)
            d.qpos[self._leg_qadr] += rng.uniform(-noise, noise, self._leg_qadr.size)
            # keep the perturbed feet out of the (flat) floor the robot starts on
            mujoco.mj_kinematics(m, d)
            # a foot's lowest point: sphere (size[1] = 0) or capsule (half-length size[1])
            t = self._tips
            reach = m.geom_size[t, 1] * np.abs(d.geom_xmat[t, 8]) + m.geom_size[t, 0]
            lowest = np.min(d.geom_xpos[t, 2] - reach)
            if lowest < 0.0:
                d.qpos[2] -= lowest
        heading = self.params.initial_heading_deg
        if heading != 0.0:
            # turn the whole standing robot about the vertical through its start point
            half = math.radians(heading) / 2.0
            qz = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
            a = self._free_qadr
            quat = np.empty(4)
            mujoco.mju_mulQuat(quat, qz, d.qpos[a + 3 : a + 7])
            d.qpos[a + 3 : a + 7] = quat
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, qz)
            v = self._free_dadr
            d.qvel[v : v + 3] = rot.reshape(3, 3) @ d.qvel[v : v + 3]  # world-frame linear
        self._pending.clear()
        self._pending.extend(np.zeros(m.nu) for _ in range(self.latency_ticks))
        d.ctrl[:] = 0.0
        mujoco.mj_forward(m, d)
        if self.imu is not None:
            self.imu.reset(seed)
            self._imu_tick = None

    # -- servos ------------------------------------------------------------------------------
    def set_servo_targets(self, q_rad: np.ndarray) -> None:
        """8 servo angles (rad) in ACTUATOR_NAMES order, clipped to +-pi/2."""
        q = np.asarray(q_rad, dtype=np.float64)
        if q.shape != (self.model.nu,):
            raise ValueError(f"expected {self.model.nu} servo targets, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("servo targets must be finite")
        np.maximum(q, -SERVO_LIMIT_RAD, out=self._target)  # the clip, without np.clip's cost
        np.minimum(self._target, SERVO_LIMIT_RAD, out=self._target)

    def _setpoints(self) -> np.ndarray:
        """This tick's servo set point at every substep, (n_substeps, nu): the latency queue,
        dead band and slew applied to the held target; the set point moves on to its last."""
        target = self._target
        if self._pending:  # latency: this tick acts on the command of latency_ticks ago
            self._pending.append(target.copy())
            target = self._pending.popleft()
        err = target - self._ctrl
        if self.deadband_rad > 0.0:
            err[np.abs(err) <= self.deadband_rad] = 0.0
        # set point after k substeps = ctrl + clip(err, -k*dmax, k*dmax): one op per tick
        seq = np.maximum(err, -self._slew)  # clip(err, -slew, slew) without np.clip's wrapper
        np.minimum(seq, self._slew, out=seq)
        seq += self._ctrl
        self._ctrl[:] = seq[-1]
        return seq

    def step_tick(self) -> None:
        """Advance one tick: n_substeps physics steps with the servo set points slewing."""
        m, d = self.model, self.data
        seq = self._setpoints()
        # the substeps in C: from the full physics state and the solver's warm start of now
        # (what the next mj_step would start from), with the set point of every substep;
        # mj_step's sensors are those of the state it started from: one row per substep
        mujoco.mj_getState(m, d, self._roll_state0[0], _ROLLOUT_STATE)
        inputs = self._roll_inputs[0]
        mujoco.mj_getState(m, d, inputs[0], _ROLLOUT_CONTROL)
        inputs[1:] = inputs[0]
        inputs[:, : m.nu] = seq
        self._rollout.rollout(
            [m],
            [d],
            self._roll_state0,
            self._roll_inputs,
            control_spec=_ROLLOUT_CONTROL,
            skip_checks=True,
            nstep=self.n_substeps,
            initial_warmstart=d.qacc_warmstart[None],
            state=self._roll_states,
            sensordata=self._roll_sensors,
        )
        if self.imu is not None:
            self._imu_exact[:] = self._roll_sensors[0, :, self._s_imu6]
            self._imu_tick = self.imu.sample(self._imu_exact)

    def step_ticks(self, n_ticks: int, runner: rollout.Rollout | None = None) -> TickBlock:
        """`n_ticks` ticks of the held target in one mujoco.rollout call: bit for bit
        n_ticks x (step_tick, read_sample) (tests/test_batch.py), with one C call per time
        cluster instead of one per tick. `runner`: the Rollout to call (one per thread when
        several threads step twins; None: this twin's, on the calling thread).
        mujoco_twin.batch does the same for many twins at once (begin and end vectorised
        over them, run_block per twin)."""
        self.begin_block(n_ticks)
        self.run_block(n_ticks, runner)
        return self.end_block(n_ticks)

    def block_buffers(self, n_ticks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(states, sensors, inputs) of step_ticks(n_ticks): (1, n_ticks * n_substeps, .)
        each, allocated at the first use (mujoco_twin.batch installs views of its own)."""
        bufs = self._block_bufs.get(n_ticks)
        if bufs is None:
            m, steps = self.model, n_ticks * self.n_substeps
            bufs = (
                np.zeros((1, steps, self._roll_states.shape[2])),
                np.zeros((1, steps, m.nsensordata)),
                np.zeros((1, steps, self._roll_inputs.shape[2])),
            )
            self._block_bufs[n_ticks] = bufs
        return bufs

    def begin_block(self, n_ticks: int) -> None:
        """step_ticks' inputs: the start state and every substep's user inputs and set points."""
        m, d, n = self.model, self.data, self.n_substeps
        mujoco.mj_getState(m, d, self._roll_state0[0], _ROLLOUT_STATE)
        rows = self.block_buffers(n_ticks)[2][0]
        mujoco.mj_getState(m, d, rows[0], _ROLLOUT_CONTROL)
        rows[1:] = rows[0]
        for k in range(n_ticks):
            rows[k * n : (k + 1) * n, : m.nu] = self._setpoints()

    def run_block(self, n_ticks: int, runner: rollout.Rollout | None = None) -> None:
        """step_ticks' physics: the rollout call from begin_block's inputs (in C, without
        the GIL), which leaves this twin's data in the block's last state."""
        m, d = self.model, self.data
        states, sensors, inputs = self._block_bufs[n_ticks]
        (runner or self._rollout).rollout(
            [m],
            [d],
            self._roll_state0,
            inputs,
            control_spec=_ROLLOUT_CONTROL,
            skip_checks=True,
            nstep=n_ticks * self.n_substeps,
            initial_warmstart=d.qacc_warmstart[None],
            state=states,
            sensordata=sensors,
        )

    def end_block(self, n_ticks: int) -> TickBlock:
        """step_ticks' readings of the block run_block ran (the IMU model sampled)."""
        n = self.n_substeps
        states, sensors, _ = self._block_bufs[n_ticks]
        # what read_sample sees after each tick: the sensors of its last substep
        ends = sensors[0, n - 1 :: n].copy()
        imu_acc = imu_gyro = None
        if self.imu is not None:
            exact = np.ascontiguousarray(sensors[0, :, self._s_imu6]).reshape(n_ticks, n, 6)
            samples = self.imu.sample_ticks(exact)
            self._imu_tick = samples[-1]
            # each tick's FIFO mean, as read_sample takes it
            means = np.add.reduce(samples, axis=1) / n
            imu_acc, imu_gyro = means[:, :3], means[:, 3:]
        force = ends[:, self._s_touch]
        return TickBlock(
            t=states[0, n - 1 :: n, 0].copy(),
            acc=ends[:, self._s_acc],
            gyro=ends[:, self._s_gyro],
            vel=ends[:, self._s_vel],
            quat=ends[:, self._s_quat],
            foot_force=force,
            contact=force > self.contact_threshold_n,
            imu_acc=imu_acc,
            imu_gyro=imu_gyro,
        )

    # -- readings ----------------------------------------------------------------------------
    def read_sample(self) -> SensorSample:
        s = self.data.sensordata.copy()  # one copy; the fields are views of it
        force = s[self._s_touch]
        imu_acc = imu_gyro = None
        if self.imu is not None:
            if self._imu_tick is None:  # nothing sampled since reset: one sample of now
                now = np.concatenate([s[self._s_acc], s[self._s_gyro]])[None, :]
                self._imu_tick = self.imu.sample(now)
            # the driver's average of the FIFO (ndarray.mean's own sum and division, unwrapped)
            mean = np.add.reduce(self._imu_tick, axis=0) / self._imu_tick.shape[0]
            imu_acc, imu_gyro = mean[:3], mean[3:]
        return SensorSample(
            t=float(self.data.time),
            acc=s[self._s_acc],
            gyro=s[self._s_gyro],
            vel=s[self._s_vel],
            quat=s[self._s_quat],
            foot_force=force,
            contact=force > self.contact_threshold_n,
            imu_acc=imu_acc,
            imu_gyro=imu_gyro,
        )

    def trunk_position(self) -> np.ndarray:
        """World xyz of the IMU site at the trunk centre."""
        return self.data.site_xpos[self._imu].copy()

    def ground_heights(self, xy: np.ndarray, top: float = 1.0) -> np.ndarray:
        """The terrain's height (world z) under each of the points xy (n, 2): a ray down
        from z = `top` to the first geom that is not the robot's. What only a simulator
        knows (a privileged teacher's input, rat_hil.sim.privileged)."""
        m, d = self.model, self.data
        out = np.empty(len(xy))
        down = np.array([0.0, 0.0, -1.0])
        geom = np.zeros(1, np.int32)
        for k, (x, y) in enumerate(np.asarray(xy, np.float64)):
            z = top
            while True:
                dist = mujoco.mj_ray(m, d, np.array([x, y, z]), down, None, 1, -1, geom)
                if dist < 0:  # nothing below (off every geom): the start plane's height
                    out[k] = 0.0
                    break
                z -= dist
                if m.body_rootid[m.geom_bodyid[geom[0]]] != self._trunk:
                    out[k] = z
                    break
                z -= 1e-6  # a robot part: look on below it
        return out

    def servo_positions(self) -> np.ndarray:
        """Current angles of the 8 actuated joints (rad), ACTUATOR_NAMES order."""
        return self.data.qpos[self._servo_qadr].copy()

    def imu_substep_samples(self) -> np.ndarray | None:
        """The IMU's readings of the last tick's substeps, (n_substeps, 6), or None."""
        return None if self._imu_tick is None else self._imu_tick.copy()

    def servo_setpoints(self) -> np.ndarray:
        """The slewed servo set points (what the servo's own controller is tracking)."""
        return self._ctrl.copy()

    @property
    def time(self) -> float:
        return float(self.data.time)
