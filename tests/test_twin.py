"""The MuJoCo twin: model structure, standing, the tendon reel, determinism, API errors."""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest

from mujoco_twin import (
    ACTUATOR_NAMES,
    FOOT_NAMES,
    SCENES,
    Twin,
    build_model,
    load_model,
    scene_path,
)
from mujoco_twin.scenes import END_MARKS

TICK_HZ = 60.0


def test_actuator_names_are_the_action_layout():
    assert ACTUATOR_NAMES == (
        "fl_hip",
        "fl_reel",
        "fr_hip",
        "fr_reel",
        "rl_hip",
        "rl_reel",
        "rr_hip",
        "rr_reel",
    )
    assert FOOT_NAMES == ("fl", "fr", "rl", "rr")


@pytest.mark.parametrize("scene", SCENES)
def test_scene_compiles_with_actuators_and_sensors(scene):
    m = load_model(scene)
    assert tuple(m.actuator(i).name for i in range(m.nu)) == ACTUATOR_NAMES
    for i in range(m.nu):
        assert m.actuator_ctrlrange[i] == pytest.approx([-1.5708, 1.5708])
        assert m.actuator_forcerange[i] == pytest.approx([-0.4, 0.4])
    types = {m.sensor(i).name: m.sensor_type[i] for i in range(m.nsensor)}
    assert types["imu_acc"] == mujoco.mjtSensor.mjSENS_ACCELEROMETER
    assert types["imu_gyro"] == mujoco.mjtSensor.mjSENS_GYRO
    assert types["imu_vel"] == mujoco.mjtSensor.mjSENS_VELOCIMETER
    assert types["imu_quat"] == mujoco.mjtSensor.mjSENS_FRAMEQUAT
    for f in FOOT_NAMES:
        assert types[f"touch_{f}"] == mujoco.mjtSensor.mjSENS_TOUCH
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.impratio == pytest.approx(3.0)
    # the physics step divides the 60 Hz tick exactly
    n = round(1.0 / TICK_HZ / m.opt.timestep)
    assert n * m.opt.timestep == pytest.approx(1.0 / TICK_HZ, rel=1e-12, abs=0)
    assert m.site("end_mark").pos[0] > 0.3
    assert m.nq == 7 + 16 and m.nv == 6 + 16


def test_mass_and_size():
    m = load_model("plane")
    trunk = m.body("trunk").id
    assert 0.22 < m.body_subtreemass[trunk] < 0.35


_NUMBER = re.compile(r"-?\d+\.?\d*(?:e-?\d+)?")


def test_generated_files_are_up_to_date():
    """The checked-in XML equals the generator's output (numbers to 1e-5, since the settled
    keyframe comes from a simulation whose last digits may differ across CPUs)."""
    for fname, text in build_model.build().items():
        stored = (scene_path("plane").parent / fname).read_text()
        stale = f"{fname} is stale: run python -m mujoco_twin.build_model"
        assert _NUMBER.sub("#", stored) == _NUMBER.sub("#", text), stale
        a = np.array([float(x) for x in _NUMBER.findall(stored)])
        b = np.array([float(x) for x in _NUMBER.findall(text)])
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-5, err_msg=stale)


def test_unknown_scene_is_a_clear_error():
    with pytest.raises(ValueError, match="plane.*planks.*uphill.*logs.*stairs"):
        scene_path("moon")
    with pytest.raises(ValueError, match="unknown scene"):
        Twin("moon")


def test_timestep_must_divide_the_tick():
    twin = Twin("plane")
    assert twin.n_substeps * twin.model.opt.timestep == pytest.approx(1 / 60, rel=1e-12)
    with pytest.raises(ValueError, match="whole number of the twin's physics steps"):
        Twin("plane", tick_hz=100.0)  # 1/480 s does not divide 10 ms
    assert Twin("plane", tick_hz=100.0, timestep=1 / 600).n_substeps == 6


def test_stands_at_zero_targets():
    twin = Twin("plane")
    twin.reset(seed=0)
    twin.set_servo_targets(np.zeros(8))
    for _ in range(30):  # 0.5 s settle
        twin.step_tick()
    z0 = twin.trunk_position()[2]
    heights, contacts = [], []
    for _ in range(int(5 * TICK_HZ)):
        twin.step_tick()
        heights.append(twin.trunk_position()[2])
        contacts.append(twin.read_sample().contact)
    heights = np.array(heights)
    assert 0.045 < z0 < 0.06  # IMU about 5.4 cm above the ground
    assert np.ptp(heights) < 0.002
    assert np.all(contacts)  # all four feet on the ground all the time
    s = twin.read_sample()
    assert s.acc[2] == pytest.approx(9.81, abs=0.3)  # specific force at rest
    assert abs(s.quat[0]) > 0.999  # level
    assert np.linalg.norm(twin.trunk_position()[:2]) < 0.005  # did not walk off
    assert s.foot_force.sum() == pytest.approx(0.2314 * 9.81, rel=0.05)


@pytest.mark.parametrize("leg", range(4))
def test_reel_flexes_knee_monotonically(leg):
    twin = Twin("plane")
    m = twin.model
    knee = m.jnt_qposadr[m.joint(f"{FOOT_NAMES[leg]}_knee").id]
    tendon = m.tendon(f"{FOOT_NAMES[leg]}_tendon").id
    knees = []
    reel_angles = np.linspace(-math.pi / 2, math.pi / 2, 7)
    for a in reel_angles:
        twin.reset()
        q = np.zeros(8)
        q[2 * leg + 1] = a
        twin.set_servo_targets(q)
        for _ in range(45):
            twin.step_tick()
        knees.append(twin.data.qpos[knee])
        # the reel servo holds the rope tension with a small load-dependent error (kp)
        assert twin.servo_positions()[2 * leg + 1] == pytest.approx(a, abs=0.06)
        # the rope is taut (at its limit) at every reel angle
        assert twin.data.ten_length[tendon] == pytest.approx(m.tendon_range[tendon, 1], abs=2e-3)
    d = np.diff(knees)
    assert np.all(d > 0.05), knees  # winding the reel flexes the knee (knee + = flexion)
    assert knees[-1] - knees[0] > 1.5  # a large part of the knee range


def test_servo_slew_limit():
    twin = Twin("plane")
    twin.set_servo_targets(np.full(8, 1.0))
    twin.step_tick()
    sp = twin.servo_setpoints()
    assert sp == pytest.approx(np.full(8, twin.servo_speed_rad_s / TICK_HZ))
    for _ in range(10):
        twin.step_tick()
    assert twin.servo_setpoints() == pytest.approx(np.ones(8))
    twin.set_servo_targets(np.full(8, 5.0))  # clipped to the servo range
    for _ in range(20):
        twin.step_tick()
    assert twin.servo_setpoints() == pytest.approx(np.full(8, math.pi / 2))
    with pytest.raises(ValueError):
        twin.set_servo_targets(np.zeros(7))


def _rollout(seed, noise):
    twin = Twin("plane")
    twin.reset(seed=seed, noise=noise)
    rng = np.random.default_rng(1)
    out = []
    for _ in range(40):
        twin.set_servo_targets(rng.uniform(-0.5, 0.5, 8))
        twin.step_tick()
        s = twin.read_sample()
        out.append(np.concatenate([s.acc, s.gyro, s.vel, s.quat, s.foot_force, [s.t]]))
    return np.array(out)


def test_deterministic_for_a_seed():
    a = _rollout(3, 0.05)
    b = _rollout(3, 0.05)
    c = _rollout(4, 0.05)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_sample_layout_and_time():
    twin = Twin("logs")
    s = twin.read_sample()
    assert s.t == 0.0 and twin.time == 0.0
    for name, n in (("acc", 3), ("gyro", 3), ("vel", 3), ("quat", 4), ("foot_force", 4)):
        arr = getattr(s, name)
        assert arr.shape == (n,) and arr.dtype == np.float64
    assert s.contact.dtype == bool and s.contact.shape == (4,)
    twin.step_tick()
    assert twin.time == pytest.approx(1 / 60)
    assert twin.end_mark_x == pytest.approx(END_MARKS["logs"])
    assert twin.trunk_position()[0] == pytest.approx(0.0, abs=1e-3)


def _ground_height(twin: Twin, x: float, y: float = 0.0) -> float:
    """Height of the terrain under (x, y), by a ray cast from above (robot excluded)."""
    geomid = np.zeros(1, dtype=np.int32)
    top = 1.0
    dist = mujoco.mj_ray(
        twin.model,
        twin.data,
        np.array([x, y, top]),
        np.array([0.0, 0.0, -1.0]),
        None,
        1,
        twin.model.body("trunk").id,
        geomid,
    )
    return top - dist


@pytest.mark.parametrize(
    ("scene", "points"),
    [
        ("plane", [(0.5, 0.0)]),
        ("planks", [(0.3, 0.01), (0.5, 0.01), (0.7, 0.01), (0.249, 0.0), (0.4, 0.0), (0.76, 0.0)]),
        ("uphill", [(0.1, 0.0), (0.12 + 0.5, 0.5 * math.tan(math.radians(10)))]),
        ("logs", [(0.15, 0.01), (0.15 + 6 * 0.15, 0.01), (0.225, 0.0), (1.2, 0.0)]),
        ("stairs", [(0.05, 0.0), (0.175, 0.01), (0.1 + 6 * 0.15 + 0.075, 0.07), (1.9, 0.07)]),
    ],
)
def test_terrain_dimensions(scene, points):
    twin = Twin(scene)
    for x, h in points:
        assert _ground_height(twin, x) == pytest.approx(h, abs=5e-4), (scene, x)
        assert _ground_height(twin, x, 0.3) == pytest.approx(h, abs=5e-4), (scene, x)
    assert twin.end_mark_x == pytest.approx(END_MARKS[scene])


@pytest.mark.parametrize("scene", SCENES)
def test_start_pose_is_clear_of_the_terrain(scene):
    twin = Twin(scene)
    for _ in range(30):
        twin.step_tick()
    assert np.all(twin.read_sample().contact)
    assert twin.trunk_position()[2] == pytest.approx(0.054, abs=0.003)
    assert np.linalg.norm(twin.trunk_position()[:2]) < 0.002


@pytest.mark.parametrize("profile", ["legacy", "realistic"])
def test_rollout_tick_is_the_mj_step_loop_bit_for_bit(profile):
    """step_tick runs a tick's substeps in one mujoco.rollout call; a twin stepped by the
    plain Python loop of mj_step it replaced (the same set points, sensors read after every
    substep) stays on the identical trajectory, IMU samples included, over a walking-like
    sequence of random commands with the profile's latency and dead band, and with a force
    applied to the trunk for a while (rollout resets the user inputs it is not given)."""
    from mujoco_twin import ImuSpec
    from mujoco_twin.params import PROFILES

    params = None if profile == "legacy" else PROFILES[profile]
    fast, slow = (Twin("stairs", imu=ImuSpec(), params=params) for _ in range(2))
    fast.reset(seed=5, noise=0.02)
    slow.reset(seed=5, noise=0.02)
    start = fast.data.qpos.copy()

    def loop_tick(t: Twin) -> np.ndarray:
        """The reference: the tick as a loop of mj_step calls, its IMU substep readings."""
        target = t._target
        if t._pending:
            t._pending.append(target.copy())
            target = t._pending.popleft()
        err = target - t._ctrl
        if t.deadband_rad > 0.0:
            err[np.abs(err) <= t.deadband_rad] = 0.0
        rows = t._ctrl + np.clip(err, -t._slew, t._slew)
        exact = np.zeros((t.n_substeps, 6))
        for k, row in enumerate(rows):
            t.data.ctrl[:] = row
            mujoco.mj_step(t.model, t.data)
            exact[k] = t.data.sensordata[t._s_imu6]
        t._ctrl[:] = rows[-1]
        assert t.imu is not None
        t._imu_tick = t.imu.sample(exact)
        return exact

    rng = np.random.default_rng(11)
    trunk = fast.model.body("trunk").id
    for cluster in range(60):
        q = rng.uniform(-1.2, 1.2, 8)
        fast.set_servo_targets(q)
        slow.set_servo_targets(q)
        # an applied force for a while, as the SITL's test stand holds the trunk: rollout must
        # keep every user input, not only the set points
        force = np.array([0.0, 0.0, 2.0, 0.0, 0.01, 0.0]) if 20 <= cluster < 40 else 0.0
        fast.data.xfrc_applied[trunk] = force
        slow.data.xfrc_applied[trunk] = force
        for _ in range(5):
            fast.step_tick()
            exact = loop_tick(slow)
            assert np.array_equal(fast._imu_exact, exact)
            a, b = fast.read_sample(), slow.read_sample()
            for field in ("t", "acc", "gyro", "vel", "quat", "foot_force", "imu_acc", "imu_gyro"):
                assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert np.array_equal(fast.data.qpos, slow.data.qpos)
    assert np.array_equal(fast.data.qvel, slow.data.qvel)
    assert np.array_equal(fast.data.qacc_warmstart, slow.data.qacc_warmstart)
    assert np.array_equal(fast.data.xfrc_applied, slow.data.xfrc_applied)
    assert np.abs(fast.data.qpos - start).max() > 0.3  # the legs moved: not a still robot
