"""The robot's numbers and rat.xml: the simulation options, trunk, servos, tendons, knees,
ankles, feet and the realistic leg parts, the leg geometry solved for the neutral pose, and the
MJCF text of the robot (mujoco_twin.build_model writes it, with the rope lengths and the
settled keyframe). Every number is explained in mujoco_twin/README.md ("Model numbers").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

# ---------------------------------------------------------------------------------------------
# Simulation options
TIMESTEP = 1.0 / 480.0  # 8 physics steps per 1/60 s tick
NOSLIP_ITERATIONS = 5
IMPRATIO = 3.0

# Trunk (rigid spine): IMU at the trunk origin, 5.4 cm above the ground when standing.
IMU_HEIGHT = 0.054
SHOULDER_X = 0.061  # 122 mm shoulder to hip, trunk centre half way
HIP_X = -0.061
SHOULDER_Y = 0.0368
HIP_Y = 0.0428
FRONT_BODY_MASS = 0.154
REAR_BODY_MASS = 0.044
HEAD_MASS = 0.023

# Servos (both servos of a leg are the same hobby servo type).
SERVO_KP = 5.0  # N m / rad; full torque (0.4 N m) at 4.6 deg of error
SERVO_KV = 0.038  # N m s / rad; stall torque / no-load speed = 0.4 / 10.5 (back-EMF slope)
SERVO_FORCE = 0.4  # N m
SERVO_ARMATURE = 1.5e-4  # kg m^2, reflected rotor inertia through the gear train
SERVO_CTRL = 1.5708  # rad
REEL_RADIUS = 0.008
REEL_RANGE = SERVO_CTRL + 0.35  # hard stop of the reel hinge, inside the linear wrap window
# Angle (rad, towards the front) of the rim site at reel angle 0: centres the reel angle range
# in the window where the wrap is one continuous arc (measured: linear for about 250 deg).
RIM_START = 0.59

# Passive joints
KNEE_DAMPING = 0.005
ANKLE_STIFFNESS = 0.1
ANKLE_DAMPING = 0.002
ANKLE_RANGE_DEG = 70.0
KNEE_ARMATURE = 2e-6  # numerical regularisation (see README)
ANKLE_ARMATURE = 1e-6
FOOT_FRICTION = 1.4
TIP_RADIUS = 0.0025
SEG_RADIUS = 0.0015
CONTACT_SOLREF = "0.005 1"  # stiffer than the default 0.02 s: a 0.23 kg robot on 2.5 mm feet
LEGACY_HIP_RANGE = 1.75  # rad, the legacy twin's hip stops (beyond the servo's travel)

# Realistic legs (TwinParams.legs = "realistic", README "Leg collision volumes"). Compiled into
# rat.xml massless and not colliding (class "real_leg"); Twin.set_params switches them on and
# the legacy thin segments and tip spheres off, so the legacy model stays bit for bit.
#: the dormant geoms' contype: a bit no geom's conaffinity has (so nothing collides with them),
#: but not 0, which would leave them out of the compiled collision tree for good
DORMANT_CONTYPE = 4
REAL_THIGH_RADIUS = 0.002  # estimate: a 4 mm thick printed link
REAL_SHIN_RADIUS = 0.002  # estimate: a 4 mm thick printed link
REAL_KNEE_RADIUS = 0.003  # estimate: the knee pin's boss with its torsion spring, 6 mm across
#: the sole pad runs the whole foot segment (the foot-sole pressure sensor's part, F), radius
#: of the legacy tip sphere so the toe's contact geometry is the legacy one
SOLE_RADIUS = TIP_RADIUS
SOLE_SITE_MARGIN = 0.001  # the sole's touch site is this much larger than the pad
#: the hip's mechanical stops: the upper leg is the servo horn's arm, the servo's 180 deg
#: output travel (paper, F) is the leg's range
REAL_HIP_RANGE = SERVO_CTRL
#: printed leg parts (assumed PLA, the material is not in F): static friction of FDM-printed PLA
#: 0.12-0.38 (Santana et al. 2020, doi:10.1177/1464420720978997), the middle of it
LEG_FRICTION = 0.25
#: the realistic leg geoms' contact priority over the terrain's 0: MuJoCo then uses their
#: friction instead of the larger of the two geoms' (the terrain's 1.0 would hide the 0.25)
LEG_PRIORITY = 1
#: the realistic leg geoms' render group: off in MuJoCo's default MjvOption (groups 0-2 on), so
#: a plain render shows the legacy legs; rat_hil/sim/render.py turns it on for the realistic twin
REAL_LEG_GROUP = 3


@dataclass(frozen=True)
class LegSpec:
    name: str  # fl, fr, rl, rr
    front: bool
    x: float
    y: float
    joint_height: float  # hip/shoulder axis above ground when standing
    upper: float
    lower: float
    foot: float
    pickup: float  # tendon pickup on the lower leg, distance from the knee
    reel_above: float  # reel centre above the hip/shoulder axis (sets the tendon length)
    knee_stiffness: float
    ext_deg: float  # interior knee angle at full extension (reel at -pi/2, rope just taut)
    flex_limit_deg: float  # smallest interior knee angle (mechanical fold stop)
    tip_dx: float  # foot tip ahead of the joint at the neutral pose
    mass_upper: float
    mass_lower: float
    mass_foot: float


def _legs() -> list[LegSpec]:
    common = dict(mass_upper=0.0009, mass_lower=0.0007, mass_foot=0.0004)
    front = dict(
        front=True,
        joint_height=0.0465,
        upper=0.0295,
        lower=0.0225,
        foot=0.0145,
        pickup=0.0145,
        reel_above=0.019,
        knee_stiffness=0.135,
        ext_deg=160.0,
        flex_limit_deg=22.0,
        tip_dx=0.0,
        **common,
    )
    rear = dict(
        front=False,
        joint_height=0.0555,
        upper=0.0317,
        lower=0.0305,
        foot=0.0205,
        pickup=0.020,
        reel_above=0.011,
        knee_stiffness=0.19,
        ext_deg=160.0,
        flex_limit_deg=40.0,
        tip_dx=0.015,
        **common,
    )
    return [
        LegSpec("fl", x=SHOULDER_X, y=SHOULDER_Y, **front),
        LegSpec("fr", x=SHOULDER_X, y=-SHOULDER_Y, **front),
        LegSpec("rl", x=HIP_X, y=HIP_Y, **rear),
        LegSpec("rr", x=HIP_X, y=-HIP_Y, **rear),
    ]


def _pickup_distance(leg: LegSpec, interior: float) -> float:
    """Router (on the hip axis) to pickup distance for an interior knee angle (rad)."""
    a, b = leg.upper, leg.pickup
    return math.sqrt(a * a + b * b - 2 * a * b * math.cos(interior))


def _interior_for_distance(leg: LegSpec, dist: float) -> float:
    a, b = leg.upper, leg.pickup
    return math.acos((a * a + b * b - dist * dist) / (2 * a * b))


def _u(theta: float) -> np.ndarray:
    """Unit vector in the x-z plane, theta from straight down, positive towards +x."""
    return np.array([math.sin(theta), 0.0, -math.cos(theta)])


@dataclass
class LegPose:
    interior0: float  # interior knee angle at the neutral pose
    interior_ext: float
    alpha: float  # upper segment angle from down
    beta: float  # lower segment
    gamma: float  # foot
    knee: np.ndarray
    ankle: np.ndarray
    tip: np.ndarray


def solve_leg(leg: LegSpec) -> LegPose:
    """Neutral pose: reel at 0 takes up r*pi/2 less rope than at full extension."""
    interior_ext = math.radians(leg.ext_deg)
    d_ext = _pickup_distance(leg, interior_ext)
    d0 = d_ext - REEL_RADIUS * math.pi / 2
    interior0 = _interior_for_distance(leg, d0)
    bend = math.pi - interior0
    drop = leg.joint_height - TIP_RADIUS  # joint to tip-sphere centre, vertical

    def pose(alpha: float) -> tuple[float, float, float] | None:
        # front knee points backwards (upper goes down-back), rear knee forwards
        beta = alpha + bend if leg.front else alpha - bend
        vert = leg.upper * math.cos(alpha) + leg.lower * math.cos(beta)
        c = (drop - vert) / leg.foot
        if not -1.0 <= c <= 1.0:
            return None
        gamma = math.acos(c)  # foot points forward-down (paw / plantigrade hind foot)
        x = leg.upper * math.sin(alpha) + leg.lower * math.sin(beta) + leg.foot * math.sin(gamma)
        return beta, gamma, x

    best = None
    for alpha in np.linspace(-1.4, 1.4, 28001):
        p = pose(float(alpha))
        if p is None:
            continue
        err = abs(p[2] - leg.tip_dx)
        if best is None or err < best[0]:
            best = (err, float(alpha), p)
    assert best is not None and best[0] < 2e-4, (leg.name, best)
    _, alpha, (beta, gamma, _) = best
    knee = leg.upper * _u(alpha)
    ankle = knee + leg.lower * _u(beta)
    tip = ankle + leg.foot * _u(gamma)
    return LegPose(interior0, interior_ext, alpha, beta, gamma, knee, ankle, tip)


def fnum(v: float) -> str:
    """A number as the XML files write it: at most 6 decimals, no trailing zeros."""
    s = f"{v:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def fvec(vec) -> str:
    """A vector as space-separated fnum()s."""
    return " ".join(fnum(float(x)) for x in vec)


def _leg_xml(
    leg: LegSpec, p: LegPose, lmax: float | None, ankle_ref: float
) -> tuple[str, str, str]:
    n = leg.name
    jz = leg.joint_height - IMU_HEIGHT
    flex_axis = "0 -1 0" if leg.front else "0 1 0"
    # knee angle 0 = neutral; positive = flexion; extension stop where the rope is just taut
    # at reel -pi/2 (spring at rest there), flexion stop at the mechanical fold limit.
    k_ext = -(p.interior_ext - p.interior0)
    k_flex = p.interior0 - math.radians(leg.flex_limit_deg)
    rim = (REEL_RADIUS + 0.0003) * np.array([math.sin(RIM_START), 0, math.cos(RIM_START)])
    pick = p.knee + leg.pickup * _u(p.beta) - p.knee  # in the lower body frame
    tip_local = p.tip - p.ankle
    ank = math.radians(ANKLE_RANGE_DEG)
    m_upper = fnum(leg.mass_upper)
    body = f"""
      <body name="{n}_reel" pos="{fvec([leg.x, leg.y, jz + leg.reel_above])}">
        <joint name="{n}_reel" class="servo" range="{fnum(-REEL_RANGE)} {fnum(REEL_RANGE)}"/>
        <geom name="{n}_reel" class="reel" mass="0.0005"/>
        <site name="{n}_rim" pos="{fvec(rim)}" size="0.0008"/>
      </body>
      <site name="{n}_side" pos="{fvec([leg.x + 0.02, leg.y, jz + leg.reel_above])}" size="0.0008"/>
      <body name="{n}_upper" pos="{fvec([leg.x, leg.y, jz])}">
        <joint name="{n}_hip" class="servo"
               range="{fnum(-LEGACY_HIP_RANGE)} {fnum(LEGACY_HIP_RANGE)}"/>
        <geom name="{n}_upper" class="leg" fromto="0 0 0 {fvec(p.knee)}" mass="{m_upper}"/>
        <geom name="{n}_thigh" class="real_leg" fromto="0 0 0 {fvec(p.knee)}"
              size="{fnum(REAL_THIGH_RADIUS)}"/>
        <site name="{n}_router" pos="0 0 0" size="0.0008"/>
        <body name="{n}_lower" pos="{fvec(p.knee)}">
          <joint name="{n}_knee" class="knee" axis="{flex_axis}"
                 stiffness="{fnum(leg.knee_stiffness)}" springref="{fnum(k_ext)}"
                 range="{fnum(k_ext)} {fnum(k_flex)}"/>
          <geom name="{n}_lower" class="leg" fromto="0 0 0 {fvec(p.ankle - p.knee)}"
                mass="{fnum(leg.mass_lower)}"/>
          <geom name="{n}_shin" class="real_leg" fromto="0 0 0 {fvec(p.ankle - p.knee)}"
                size="{fnum(REAL_SHIN_RADIUS)}"/>
          <geom name="{n}_knee" class="real_leg" type="sphere" size="{fnum(REAL_KNEE_RADIUS)}"/>
          <site name="{n}_pickup" pos="{fvec(pick)}" size="0.0008"/>
          <body name="{n}_foot" pos="{fvec(p.ankle - p.knee)}">
            <joint name="{n}_ankle" class="ankle" range="{fnum(-ank)} {fnum(ank)}"
                   springref="{fnum(ankle_ref)}"/>
            <geom name="{n}_foot" class="leg" fromto="0 0 0 {fvec(tip_local)}"
                  mass="{fnum(leg.mass_foot)}" contype="0" conaffinity="0"/>
            <geom name="{n}_tip" class="tip" pos="{fvec(tip_local)}"/>
            <site name="{n}_touch" class="touch" pos="{fvec(tip_local)}"/>
            <geom name="{n}_sole" class="sole" fromto="0 0 0 {fvec(tip_local)}"/>
            <site name="{n}_sole" class="sole" fromto="0 0 0 {fvec(tip_local)}"/>
          </body>
        </body>
      </body>"""
    rng = "0 1" if lmax is None else f"0 {fnum(lmax)}"
    tendon = f"""
    <spatial name="{n}_tendon" class="rope" range="{rng}">
      <site site="{n}_rim"/>
      <geom geom="{n}_reel" sidesite="{n}_side"/>
      <site site="{n}_router"/>
      <site site="{n}_pickup"/>
    </spatial>"""
    kp = SERVO_KP
    act = f"""
    <position name="{n}_hip" joint="{n}_hip" class="servo" kp="{fnum(kp)}"/>
    <position name="{n}_reel" joint="{n}_reel" class="servo" kp="{fnum(kp)}"/>"""
    return body, tendon, act


def rat_xml(
    lmax: dict[str, float] | None = None,
    home_qpos: np.ndarray | None = None,
    ankle_ref: dict[str, float] | None = None,
) -> str:
    legs = _legs()
    poses = {leg.name: solve_leg(leg) for leg in legs}
    bodies, tendons, acts = [], [], []
    for leg in legs:
        b, t, a = _leg_xml(
            leg,
            poses[leg.name],
            None if lmax is None else lmax[leg.name],
            0.0 if ankle_ref is None else ankle_ref[leg.name],
        )
        bodies.append(b)
        tendons.append(t)
        acts.append(a)
    sensors = "\n".join(
        [f'    <touch name="touch_{leg.name}" site="{leg.name}_touch"/>' for leg in legs]
        + [f'    <touch name="sole_{leg.name}" site="{leg.name}_sole"/>' for leg in legs]
    )
    if home_qpos is None:
        home = f"0 0 {fnum(IMU_HEIGHT + 0.0005)} 1 0 0 0" + " 0" * 16
    else:
        home = " ".join(f"{x:.7g}" for x in home_qpos)
    dt = repr(TIMESTEP)
    return f"""<!-- Rat robot (NeRmo-like tendon-driven quadruped) twin for rat-hil.
     GENERATED by `python -m mujoco_twin.build_model`; edit the numbers there, not here.
     Every number is documented in mujoco_twin/README.md. Robot faces +x, z up. -->
<mujoco model="rat">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{dt}" integrator="implicitfast" cone="elliptic" impratio="{fnum(IMPRATIO)}"
          noslip_iterations="{NOSLIP_ITERATIONS}"/>

  <default>
    <default class="rat">
      <geom contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001"
            solref="{CONTACT_SOLREF}" rgba="0.55 0.55 0.6 1"/>
      <site group="4" rgba="1 0.4 0 1"/>
      <default class="servo">
        <joint type="hinge" axis="0 -1 0" armature="{fnum(SERVO_ARMATURE)}" damping="0.0005"/>
        <position ctrlrange="{fnum(-SERVO_CTRL)} {fnum(SERVO_CTRL)}"
                  forcerange="{fnum(-SERVO_FORCE)} {fnum(SERVO_FORCE)}" kv="{fnum(SERVO_KV)}"/>
      </default>
      <default class="knee">
        <joint type="hinge" damping="{fnum(KNEE_DAMPING)}" armature="{fnum(KNEE_ARMATURE)}"/>
      </default>
      <default class="ankle">
        <joint type="hinge" axis="0 1 0" stiffness="{fnum(ANKLE_STIFFNESS)}" springref="0"
               damping="{fnum(ANKLE_DAMPING)}" armature="{fnum(ANKLE_ARMATURE)}"/>
      </default>
      <default class="leg">
        <geom type="capsule" size="{fnum(SEG_RADIUS)}" rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="tip">
        <geom type="sphere" size="{fnum(TIP_RADIUS)}" friction="{fnum(FOOT_FRICTION)} 0.005 0.0001"
              rgba="0.8 0.3 0.3 1" mass="0.0001"/>
      </default>
      <default class="real_leg">
        <geom type="capsule" contype="{DORMANT_CONTYPE}" conaffinity="0" mass="0"
              group="{REAL_LEG_GROUP}" priority="{LEG_PRIORITY}"
              friction="{fnum(LEG_FRICTION)} 0.005 0.0001" rgba="0.35 0.35 0.5 0.5"/>
      </default>
      <default class="sole">
        <geom type="capsule" size="{fnum(SOLE_RADIUS)}" contype="{DORMANT_CONTYPE}"
              conaffinity="0" mass="0" group="{REAL_LEG_GROUP}" priority="{LEG_PRIORITY}"
              friction="{fnum(FOOT_FRICTION)} 0.005 0.0001" rgba="0.8 0.3 0.3 0.5"/>
        <site type="capsule" size="{fnum(SOLE_RADIUS + SOLE_SITE_MARGIN)}" group="3"
              rgba="0.2 0.9 0.2 0.3"/>
      </default>
      <default class="touch">
        <site type="sphere" size="{fnum(TIP_RADIUS + 0.001)}" group="3" rgba="0.2 0.9 0.2 0.4"/>
      </default>
      <default class="reel">
        <geom type="cylinder" size="{fnum(REEL_RADIUS)} 0.002" zaxis="0 1 0" contype="0"
              conaffinity="0" rgba="0.9 0.75 0.2 1"/>
      </default>
      <default class="rope">
        <tendon limited="true" width="0.0006" rgba="0.95 0.95 0.95 1"
                solreflimit="0.005 1" solimplimit="0.95 0.99 0.001"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" childclass="rat" pos="0 0 {fnum(IMU_HEIGHT + 0.0005)}">
      <freejoint name="root"/>
      <camera name="track" mode="trackcom" pos="0.05 -0.45 0.2" xyaxes="1 0 0 0 0.4 1"/>
      <geom name="front_body" type="box" size="0.0537 0.029 0.018" pos="0.026 0 0.003"
            mass="{fnum(FRONT_BODY_MASS)}"/>
      <geom name="rear_body" type="box" size="0.0475 0.031 0.016" pos="-0.075 0 0.003"
            mass="{fnum(REAR_BODY_MASS)}"/>
      <geom name="head" type="ellipsoid" size="0.0225 0.018 0.016" pos="0.1 0 0.006"
            mass="{fnum(HEAD_MASS)}"/>
      <site name="imu" pos="0 0 0" size="0.003" group="3"/>
{"".join(bodies)}
    </body>
  </worldbody>

  <tendon>{"".join(tendons)}
  </tendon>

  <actuator>{"".join(acts)}
  </actuator>

  <sensor>
    <accelerometer name="imu_acc" site="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <velocimeter name="imu_vel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
{sensors}
  </sensor>

  <keyframe>
    <key name="home" qpos="{home}" ctrl="0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
"""


def tendon_lengths_at_neutral(xml: str) -> dict[str, float]:
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = {}
    for leg in _legs():
        tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, f"{leg.name}_tendon")
        out[leg.name] = float(data.ten_length[tid])
    return out
