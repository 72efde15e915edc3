"""The twin side of a SITL or HITL: what the SITL (rat_hil.sim.sitl.firmware.Sitl) and the
HITL (rat_hil.sim.hitl: the firmware image on an emulated Cortex-M4) share beyond the pty and
the frame clock (clock.FrameClock): the twin with its servo model and injected errors, limp
servos, episodes and their ground truth, the viewer and the SITL-only test stand (hold()).

Each firmware frame yields the servo pulses; the bridge turns them back into servo angles with
the servo model (the default calibration: what the physical servo does with a pulse), drives
the twin one tick (_physics_tick) and returns the tick's sensor sample for the firmware.
"""

from __future__ import annotations

import dataclasses
import queue
from collections.abc import Callable
from typing import Any

import numpy as np

from rat_hil.link.codec import Codec
from rat_hil.link.messages import SitlTruth
from rat_hil.link.truth import SITL_COMPONENT_ID, truth_fields
from rat_hil.protocol import FIRMWARE_SYSTEM_ID
from rat_hil.sim.sitl.clock import FrameClock
from rat_hil.sim.sitl.miscalibration import FootErrors, ImuErrors, ServoErrors, ServoModel
from rat_hil.sim.sitl.options import HOLD_MASS_FACTOR, Event, Fixture, SitlOptions


class TwinBridge(FrameClock):
    """The twin behind the host's pty and the frame schedule; a subclass supplies the firmware:
    _feed_host (host bytes in), _firmware_out (bytes to the host), _frame (one firmware frame),
    _fw_state. run() loops until stop(); safe to stop() from another thread."""

    def __init__(
        self, options: SitlOptions | None = None, on_event: Callable[[Event], None] | None = None
    ) -> None:
        import mujoco_twin

        opt = options or SitlOptions()
        if opt.servo_input not in ("pulse", "angle"):
            raise ValueError(f"servo_input must be 'pulse' or 'angle', got {opt.servo_input!r}")
        if opt.miscalibrate is not None and opt.servo_input != "pulse":
            raise ValueError(
                "miscalibrate acts on what the servos make of the pulses: it needs "
                "servo_input 'pulse'"
            )
        errors = None if opt.miscalibrate is None else ServoErrors.draw(opt.miscalibrate)
        self.servo = ServoModel(errors)
        # The IMU model always runs; its readings replace the exact acc/gyro of the sample only
        # when the firmware estimates (RAT_OBS_MODE_ESTIMATED), so that the other modes stay
        # the paper's privileged observation, unchanged.
        imu = mujoco_twin.ImuSpec()
        self.foot_errors: FootErrors | None = None
        if opt.miscalibrate is not None:
            imu = ImuErrors.draw(opt.miscalibrate).spec(imu)
            self.foot_errors = FootErrors.draw(opt.miscalibrate)
        self.twin = mujoco_twin.Twin(
            opt.terrain, tick_hz=opt.tick_hz, imu=imu, params=opt.twin_params
        )
        # the SITL-only test stand (hold()): requested by another thread, applied by this one
        self._fixture: Fixture | None = None  # what holds the trunk now (this thread's)
        self._fixture_pending = False  # _fixture is to be put in place at the next tick
        self._fixture_requests: queue.SimpleQueue[Fixture | None] = queue.SimpleQueue()
        self._root = int(self.twin.model.jnt_bodyid[0])  # the trunk: the free joint's body
        self._root_mass = float(self.twin.model.body_mass[self._root])
        self._root_inertia = self.twin.model.body_inertia[self._root].copy()
        self._imu_started = False  # the IMU was re-seeded at the episode's first cluster tick
        self._fw_estimated = False  # RAT_OBS_MODE_ESTIMATED: the firmware gets the IMU samples
        self._gain = self.twin.model.actuator_gainprm[:, 0].copy()
        self._bias = self.twin.model.actuator_biasprm[:, 1:3].copy()
        self._limp = False
        self.codec = Codec(FIRMWARE_SYSTEM_ID, SITL_COMPONENT_ID)
        self.episodes = 0
        self.episode_seed: int | None = None  # seed of the current episode's start pose
        self._start = np.zeros(3)
        self.physics_ticks = 0
        super().__init__(opt, on_event)  # the pty's state last: nothing to close on an error
        #: shows the twin (rat_hil.sim.sitl.view.SitlView: `rat-hil sitl --viewer`), updated by
        #: run() after each frame, on run()'s thread; None: nothing shown
        self.view: Any = None

    def close(self) -> None:
        if self.view is not None:
            self.view.close()
            self.view = None
        super().close()

    def _after_frame(self) -> None:
        if self.view is not None:
            self.view.update(self.twin)

    # -- episodes and truth -------------------------------------------------------------------
    def _new_episode(self, requested: int | None) -> None:
        """Arming starts an episode: the twin is put back at the start pose, drawn with the
        seed of the host's last RAT_CMD_SITL_RESET (LinkRobot.reset(seed)), else with
        --seed + episode (None without --seed)."""
        if requested is not None:
            seed: int | None = requested
        else:
            seed = None if self.opt.seed is None else self.opt.seed + self.episodes
        self.twin.reset(seed=seed, noise=self.opt.reset_noise)
        self._home_qpos = self.twin.data.qpos.copy()
        self._fixture_pending = self._fixture is not None  # a held robot stays held
        self._imu_started = False
        self._set_limp(False)
        self.episodes += 1
        self.episode_seed = seed
        self._start = self.twin.trunk_position().copy()
        self._event(
            "episode",
            episode=self.episodes,
            frame=self.frames,
            seed=seed,
            requested=requested is not None,
        )

    def _truth_frame(self, cluster_id: int, tick: int) -> bytes:
        """RAT_SITL_TRUTH of the twin now, for the cluster state (cluster_id, tick)."""
        fields = truth_fields(self.twin.trunk_position(), self._start, self.twin.end_mark_x)
        bus = getattr(self, "can_bus", None)
        if bus is not None:  # the CAN SITL: its frames through the DBC (cantools)
            fields["position"] = tuple(fields["position"])
            bus.sitl_message(
                SitlTruth(cluster_id=cluster_id, tick=tick, episode=self.episodes, **fields)
            )
            return bus.take(0)
        return self.codec.pack(
            "rat_sitl_truth", cluster_id=cluster_id, tick=tick, episode=self.episodes, **fields
        )

    # -- the SITL-only test stand ---------------------------------------------------------------
    def hold(self, fixture: Fixture | None) -> None:
        """SITL-only (no robot has it): hold the trunk still in the air (a Fixture), or put it
        back on its feet at the episode's start pose (None). Safe from another thread: applied
        at the next physics tick (a host stepping the robot sees it from its next cluster on)."""
        self._fixture_requests.put(fixture)

    def _apply_fixture(self) -> None:
        import mujoco

        m, d, b = self.twin.model, self.twin.data, self._root
        f = self._fixture
        if self._fixture_pending:
            self._fixture_pending = False
            factor = HOLD_MASS_FACTOR if f is not None else 1.0
            m.body_mass[b] = self._root_mass * factor
            m.body_inertia[b] = self._root_inertia * factor
            home = getattr(self, "_home_qpos", d.qpos.copy())
            if f is None:
                # back on its feet as the episode started (the settled keyframe, legs too: a
                # robot put down with its legs as they hung may rest on three of its feet)
                d.qpos[:] = home
                d.qvel[:] = 0.0
                d.xfrc_applied[b] = 0.0
            else:
                d.qpos[:2] = home[:2]
                d.qpos[2] = f.height_m
                q = np.asarray(f.quat, np.float64)
                d.qpos[3:7] = q / np.linalg.norm(q)
                d.qvel[:6] = 0.0
            mujoco.mj_forward(m, d)
        if f is not None:
            # gravity of the (heavy) trunk cancelled at its centre of mass: it stays where it
            # is, and its accelerometer reads what a held one does (the reaction to gravity)
            d.xfrc_applied[b, :3] = -m.opt.gravity * m.body_mass[b]
            d.xfrc_applied[b, 3:] = 0.0

    # -- physics ----------------------------------------------------------------------------------
    def _set_limp(self, limp: bool) -> None:
        """Servos without pulses are limp: the position actuators lose their stiffness."""
        if limp == self._limp:
            return
        m = self.twin.model
        if limp:
            m.actuator_gainprm[:, 0] = 0.0
            m.actuator_biasprm[:, 1:3] = 0.0
        else:
            m.actuator_gainprm[:, 0] = self._gain
            m.actuator_biasprm[:, 1:3] = self._bias
        self._limp = limp

    def _physics_tick(
        self, enabled: bool, pulse_us: Any, angle_rad: Any = None, in_cluster: bool = False
    ) -> Any:
        """One tick of the twin under these outputs; returns its sensor sample.

        Outputs off (no pulses): limp servos. The servo input is the angle the servo makes of
        the pulse (servo_input "pulse"), or the firmware's float angle ("angle"). With an
        estimating firmware the sample's acc/gyro are the IMU model's."""
        if enabled:
            if self.opt.servo_input == "pulse" or angle_rad is None:
                targets = self.servo.angles(pulse_us)
            else:
                targets = np.asarray(angle_rad, np.float64)
            self.twin.set_servo_targets(targets)
            self._set_limp(False)
        else:
            self._set_limp(True)
        if in_cluster and not self._imu_started and self.twin.imu is not None:
            # The frames between the arm and the first action are a timing accident of the
            # link; the IMU's stream starts with the episode's first cluster, as on SimRobot.
            self.twin.imu.reset(self.episode_seed)
            self._imu_started = True
        while not self._fixture_requests.empty():  # the newest request wins
            self._fixture = self._fixture_requests.get()
            self._fixture_pending = True
        if self._fixture is not None or self._fixture_pending:
            self._apply_fixture()
        self.twin.step_tick()
        self.physics_ticks += 1
        sample = self.twin.read_sample()
        if self._fw_estimated:
            sample = dataclasses.replace(sample, acc=sample.imu_acc, gyro=sample.imu_gyro)
        if self.foot_errors is not None:  # the foot sensors' readings, and an uncalibrated
            # board's contact bits from them (FootErrors)
            reading = self.foot_errors.reading(sample.foot_force)
            sample = dataclasses.replace(
                sample, foot_force=reading, contact=reading > self.twin.contact_threshold_n
            )
        return sample
