"""What a servo's reference poses look like: the twin's leg, seen from the side, at each pose.

The servo step (calibration/servos.py) asks the operator to jog a leg to ZERO and to PLUS; a
person needs to know what the leg looks like there, so each prompt shows the leg's outline
(shoulder or hip axis, knee, ankle, foot tip) as the twin has it at that pose with the trunk
held still and the legs hanging free (the robot on its stand), in mm from the axis: x forward,
z up. LEG_POINTS holds those outlines, measured on the twin by measure() (`python -m
calibration.poses` prints them again; tests/test_calibrate_servos.py checks that they are
still the twin's). The left and right legs of a pair are the same in this view.

Hip: ZERO is the leg as it stands at servo angle 0 (front: the foot tip under the shoulder;
rear: 14 mm ahead of the hip), PLUS the whole leg swung REF_RAD forward about the axis.
Reel: ZERO is the rope just taut with the knee at its neutral angle, PLUS the reel wound
REF_RAD (the knee folds, the foot tip comes up), the hip held at its own ZERO.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

#: the PLUS pose's distance from ZERO (rad); calibration.servos.REF_RAD is this one
REF_RAD = 0.5

Point = tuple[float, float]
#: (front|rear, zero|hip_plus|reel_plus) -> axis, knee, ankle, foot tip (mm from the axis,
#: x forward, z up), measured by measure() on the default twin, trunk held, legs free
LEG_POINTS: dict[tuple[str, str], tuple[Point, ...]] = {
    ("front", "zero"): ((0.0, 0.0), (-24.6, -16.3), (-9.6, -33.2), (-0.7, -44.6)),
    ("front", "hip_plus"): ((0.0, 0.0), (-13.7, -26.1), (7.4, -33.7), (20.8, -39.5)),
    ("front", "reel_plus"): ((0.0, 0.0), (-24.6, -16.3), (-5.6, -28.4), (6.2, -36.9)),
    ("rear", "zero"): ((0.0, 0.0), (19.3, -25.2), (-3.7, -45.2), (14.2, -55.2)),
    ("rear", "hip_plus"): ((0.0, 0.0), (29.0, -12.8), (18.5, -41.5), (39.0, -41.7)),
    ("rear", "reel_plus"): ((0.0, 0.0), (19.3, -25.2), (-7.6, -39.5), (7.5, -53.3)),
}
#: ticks the twin is given to settle at a pose in measure() (2 s at 60 Hz)
SETTLE_TICKS = 120


def leg_of(servo_name: str) -> tuple[str, str, str]:
    """("front"|"rear", "left"|"right", "hip"|"reel") of a servo name such as fl_hip."""
    foot, kind = servo_name.split("_")
    return ("front" if foot[0] == "f" else "rear", "left" if foot[1] == "l" else "right", kind)


def knee_interior_deg(points: Sequence[Point]) -> float:
    """The knee's interior angle (deg) between the upper and the lower segment."""
    (ax, az), (kx, kz), (nx, nz) = points[0], points[1], points[2]
    a = math.atan2(az - kz, ax - kx) - math.atan2(nz - kz, nx - kx)
    return abs(math.degrees(math.remainder(a, 2 * math.pi)))


def _tip(points: Sequence[Point], axis: str) -> str:
    x, z = points[-1]
    where = (
        "under"
        if abs(x) < 2.0
        else (f"{abs(x):.0f} mm ahead of" if x > 0 else f"{abs(x):.0f} mm behind")
    )
    return f"the foot tip {where} the {axis} axis, {-z:.0f} mm below it"


def describe(servo_name: str, pose: str) -> str:
    """What the leg of this servo looks like at a reference pose ("zero" or "plus")."""
    end, side, kind = leg_of(servo_name)
    axis = "shoulder" if end == "front" else "hip"
    knee = "back" if end == "front" else "forward"
    zero = LEG_POINTS[(end, "zero")]
    leg = f"{end} {side} leg"
    if kind == "hip":
        if pose == "zero":
            return (
                f"{leg} as it hangs at servo angle 0: {_tip(zero, axis)}, the knee pointing {knee}"
            )
        plus = LEG_POINTS[(end, "hip_plus")]
        return (
            f"{leg} swung {math.degrees(REF_RAD):.1f} deg FORWARD about the {axis} axis "
            f"from ZERO, knee unchanged: {_tip(plus, axis)}"
        )
    if pose == "zero":
        return (
            f"{leg}, {axis} at its ZERO: the rope just taut, the knee at its neutral angle "
            f"({knee_interior_deg(zero):.0f} deg inside, pointing {knee}): {_tip(zero, axis)}"
        )
    plus = LEG_POINTS[(end, "reel_plus")]
    lift = plus[-1][1] - zero[-1][1]
    return (
        f"{leg}: the reel wound {math.degrees(REF_RAD):.1f} deg from ZERO (rope taken up), "
        f"the knee folded to {knee_interior_deg(plus):.0f} deg inside (ZERO "
        f"{knee_interior_deg(zero):.0f}), the foot tip {lift:.0f} mm higher: "
        f"{_tip(plus, axis)}"
    )


#: the picture's scale: mm per character column and per row (a character is about twice as
#: tall as it is wide, so the leg keeps its shape)
COL_MM, ROW_MM = 3.0, 6.0


def picture(servo_name: str, pose: str) -> str:
    """A side view (forward to the right) of the leg at ZERO and, for PLUS, beside it at PLUS:
    O the shoulder/hip axis, o knee and ankle, * the foot tip."""
    end, _, kind = leg_of(servo_name)
    zero = LEG_POINTS[(end, "zero")]
    views = [("ZERO", zero)]
    if pose == "plus":
        views.append(("PLUS", LEG_POINTS[(end, f"{kind}_plus")]))
    xs = [x for _, pts in views for x, _ in pts]
    zs = [z for _, pts in views for _, z in pts]
    x0, x1 = min(xs) - COL_MM, max(xs) + COL_MM
    cols = int(math.ceil((x1 - x0) / COL_MM)) + 1
    rows = round(-min(zs) / ROW_MM) + 1
    grids = [_draw(pts, x0, cols, rows) for _, pts in views]
    lines = ["    ".join("trunk".center(cols, "=") for _ in views)]
    for r in range(rows):
        lines.append("    ".join("".join(g[r]) for g in grids).rstrip())
    lines.append("    ".join(title.center(cols) for title, _ in views).rstrip())
    return "\n".join(["forward ->", *lines])


def _draw(points: Sequence[Point], x0: float, cols: int, rows: int) -> list[list[str]]:
    grid = [[" "] * cols for _ in range(rows)]

    def cell(x: float, z: float) -> tuple[int, int]:
        return round(-z / ROW_MM), round((x - x0) / COL_MM)

    for (ax, az), (bx, bz) in zip(points, points[1:], strict=False):
        dc, dr = (bx - ax) / COL_MM, (az - bz) / ROW_MM  # screen: right, down
        ch = _stroke(dc, dr)
        n = int(max(abs(dc), abs(dr)) * 2) + 1
        for i in range(n + 1):
            r, c = cell(ax + (bx - ax) * i / n, az + (bz - az) * i / n)
            if 0 <= r < rows and 0 <= c < cols:
                grid[r][c] = ch
    for i, (x, z) in enumerate(points):
        r, c = cell(x, z)
        grid[r][c] = "O" if i == 0 else "*" if i == len(points) - 1 else "o"
    return grid


def _stroke(dc: float, dr: float) -> str:
    """The character of a segment going dc columns right and dr rows down."""
    a = math.degrees(math.atan2(dr, dc)) % 180.0  # 0: horizontal, 90: vertical
    if a < 22.5 or a >= 157.5:
        return "-"
    if a < 67.5:
        return "\\"
    if a < 112.5:
        return "|"
    return "/"


def pose_text(servo_name: str, pose: str) -> str:
    """The prompt's description and picture of a reference pose of this servo."""
    return f"{describe(servo_name, pose)}\n{picture(servo_name, pose)}"


def measure() -> dict[tuple[str, str], tuple[Point, ...]]:
    """The outlines of LEG_POINTS measured on the default twin for each leg: (fl|fr|rl|rr,
    pose) -> points. The trunk is held still in the air (the robot on its stand), the servos
    at the pose's angles for SETTLE_TICKS; the points are in the trunk's x-z plane (mm,
    rounded to 0.1) relative to the leg's shoulder/hip axis."""
    import mujoco
    import numpy as np

    from mujoco_twin import Twin
    from mujoco_twin.names import FOOT_NAMES

    twin = Twin("plane")
    twin.reset()
    m, d = twin.model, twin.data

    def hold() -> None:  # the trunk still, level, 0.3 m up: only the legs move
        d.qpos[2] = 0.3
        d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        d.qvel[:6] = 0.0

    out: dict[tuple[str, str], tuple[Point, ...]] = {}
    for pose, hip, reel in (
        ("zero", 0.0, 0.0),
        ("hip_plus", REF_RAD, 0.0),
        ("reel_plus", 0.0, REF_RAD),
    ):
        twin.set_servo_targets(np.array([hip, reel] * 4))
        for _ in range(SETTLE_TICKS):
            hold()
            mujoco.mj_forward(m, d)
            twin.step_tick()
        hold()
        mujoco.mj_forward(m, d)
        for leg in FOOT_NAMES:
            axis = d.xpos[m.body(f"{leg}_upper").id]
            where = (
                axis,
                d.xpos[m.body(f"{leg}_lower").id],
                d.xpos[m.body(f"{leg}_foot").id],
                d.site_xpos[m.site(f"{leg}_touch").id],
            )
            out[(leg, pose)] = tuple(
                (round(float(p[0] - axis[0]) * 1e3, 1), round(float(p[2] - axis[2]) * 1e3, 1))
                for p in where
            )
    return out


if __name__ == "__main__":
    for (leg, pose), pts in measure().items():
        if leg in ("fl", "rl"):  # the right legs are the same in this view (the test checks)
            print(f"    ({leg_of(leg + '_hip')[0]!r}, {pose!r}): {pts!r},")
