"""Python reference of the MCU's state estimator (firmware/core/src/ratfw_estimator.c).

The same filter, the same equations, in float64; the velocity filter is filterpy's
KalmanFilter. tests/test_estimator_parity.py holds the C core to this on twin traces of all
five scenes. Per tick (dt = 1 / tick rate), with the driver's IMU sample (acc, gyro in the
trunk frame), the foot contacts and the servo angles the firmware commanded:

0. the first INIT_TICKS ticks after reset (the neutral reset cluster): attitude = the rotation
   taking the mean accelerometer direction to world up with zero yaw (the heading at reset is
   the zero of yaw), velocity 0, gyro bias 0 (the robot is not still enough in that cluster
   to calibrate it: the start pose settles at 2-4 deg/s; Mahony's integral learns the tilt
   axes, the yaw-axis bias is unobservable without a magnetometer);
1. servo model (the robot's): the command the servos act on is the one servo_latency_ticks
   ago (the first since reset while there are fewer);
   s += clip(cmd - s, +-servo_speed * dt) (the servos' slew), then
   the joints' lag behind it: j += alpha (s - j), alpha = dt / (joint_tau + dt);
   foot tip r_i = poly_i(j_hip, j_reel) (the robot's leg table, EstimatorParams.legs; the
   twin's leg_geometry.py by default), r_dot_i = (r_i - r_i_prev) / dt;
2. attitude, Mahony on the specific force itself, not its direction, and not gated:
   v = R^T e_z; a' = a - c R^T a_lin with a_lin = (v_world - v_world_prev) / dt the velocity
   filter's change over the last tick and c = lin_acc_comp (0 by default: a' = a);
   e = (a' / g) x v; b -= ki * e * dt; w = gyro - b;
   q += dt/2 * q x (0, w + kp * e); q /= |q|. Why: over a gait cycle the world-frame mean
   of the specific force is g exactly (the trunk's mean acceleration is ~0), so weighting by
   |a| keeps the low-passed error unbiased; normalising or gating at |a| ~ g keeps mostly the
   flight phases and biases it by 1-4 deg (docs/estimation.md, "The filter", 2.);
3. velocity KF, x = (v_world, b_acc_body), predict:
   v += (R (a - b_acc) - g e_z) dt  (F = [[I, -R dt], [0, I]], B u = (R a - g e_z) dt),
   P = F P F^T + diag(q_vel dt I, q_acc_bias dt I);
4. stance correction with the feet in contact this tick and the one before (n of them; a
   touch-down tick is an impact, its foot still moves): z = R * mean_i(-(r_dot_i + w x r_i)),
   H = [I 0], R_z = r_leg^2 / n I (Joseph-form update, as filterpy's);
5. output: body velocity R^T v, gyro - b, q (yaw relative to the heading at reset).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_TICK_HZ, N_SERVOS
from rat_hil.estimation.output import EstimatorOutput, contact_array
from rat_hil.estimation.params import DEFAULT_PARAMS, EstimatorParams

#: Ticks at the start of an episode that calibrate the gyro bias and the initial attitude.
INIT_TICKS = 5


def basis(hip: np.ndarray, reel: np.ndarray) -> np.ndarray:
    """Cubic monomials of (hip, reel), the order of ratfw_estimator.c's leg_basis()."""
    h, r = np.asarray(hip, float), np.asarray(reel, float)
    one = np.ones_like(h)
    return np.stack(
        [one, h, r, h * h, h * r, r * r, h * h * h, h * h * r, h * r * r, r * r * r], axis=-1
    )


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_gravity(acc: np.ndarray) -> np.ndarray:
    """Shortest rotation taking the measured up direction (body) to world +z: zero yaw."""
    n = float(np.linalg.norm(acc))
    if n < 1e-6:
        return np.array([1.0, 0.0, 0.0, 0.0])
    ax, ay, az = acc / n
    if az < -0.999:  # upside down: any half turn about a horizontal axis
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + az, ay, -ax, 0.0])
    return q / np.linalg.norm(q)


def _kalman_filter(dim_x: int, dim_z: int) -> Any:
    # filterpy is the [estimation] extra: only this reference (tests, benches) needs it; the
    # robot path runs the C estimator (c_estimator.py), which the plain install carries.
    try:
        from filterpy.kalman import KalmanFilter
    except ModuleNotFoundError as e:
        from rat_hil.core.extras import install_command

        raise ModuleNotFoundError(
            "the Python reference estimator needs filterpy, the [estimation] extra: "
            + install_command("estimation")
        ) from e
    return KalmanFilter(dim_x=dim_x, dim_z=dim_z)


class ReferenceEstimator:
    """Attitude (Mahony) + body velocity (linear KF, filterpy) from IMU and leg kinematics."""

    def __init__(
        self, tick_hz: float = DEFAULT_TICK_HZ, params: EstimatorParams = DEFAULT_PARAMS
    ) -> None:
        self.dt = 1.0 / float(tick_hz)
        self.p = params
        self.poly = params.leg_table()  # (4, 3, 10): the robot's, or the twin's LEG_POLY
        self.kf = _kalman_filter(dim_x=6, dim_z=3)
        self.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        self.reset()

    def reset(self) -> None:
        p = self.p
        self.k = 0
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.bg = np.zeros(3)
        self.acc_sum = np.zeros(3)
        self.servo = np.zeros(N_SERVOS)
        self.joint = np.zeros(N_SERVOS)
        self.feet = np.zeros((4, 3))
        self.cmd_hist: deque[np.ndarray] = deque(maxlen=max(p.servo_latency_ticks, 1))
        self.prev_contact = np.zeros(4, bool)
        self.legs_restart = False
        self.lin_acc = np.zeros(3)  # world, the velocity filter's change over the last tick
        self.kf.x = np.zeros((6, 1))
        self.kf.P = np.diag([p.p0_vel**2] * 3 + [p.p0_acc_bias**2] * 3)

    def rearm(self) -> None:
        """An episode's start on a robot (ratfw_est_rearm): attitude and biases kept, the
        heading zeroed (the swing part of q, z component 0, as quat_from_gravity's), the
        velocity 0 with its initial covariance (cross terms 0, the bias block kept), the leg
        odometry restarted from the next tick's command. No-op while initialising."""
        if self.k < INIT_TICKS:
            return
        w, x, y, z = self.q
        n = float(np.sqrt(w * w + z * z))
        if n >= 1e-6:
            self.q = np.array([n, (w * x + z * y) / n, (w * y - z * x) / n, 0.0])
        self.kf.x[:3] = 0.0
        self.kf.P[:3, :] = 0.0
        self.kf.P[:, :3] = 0.0
        self.kf.P[:3, :3] = np.eye(3) * self.p.p0_vel**2
        self.lin_acc = np.zeros(3)  # the velocity restarts: no acceleration from the jump
        self.cmd_hist.clear()
        self.legs_restart = True

    def legs(self, s: np.ndarray) -> np.ndarray:
        """Foot tips (4, 3) in the trunk frame for servo set points s (8,)."""
        out = np.empty((4, 3))
        for leg in range(4):
            out[leg] = self.poly[leg] @ basis(s[2 * leg], s[2 * leg + 1])
        return out

    def step(
        self, acc: np.ndarray, gyro: np.ndarray, contacts: int | Sequence[bool], angles: np.ndarray
    ) -> EstimatorOutput:
        p, dt = self.p, self.dt
        acc = np.asarray(acc, float)
        gyro = np.asarray(gyro, float)
        cmd = self._acting(np.asarray(angles, float))
        if self.k < INIT_TICKS:  # 0. standing: calibrate
            self.k += 1
            self.acc_sum += acc
            self.q = quat_from_gravity(self.acc_sum / self.k)
            self.servo = cmd.copy()
            self.joint = cmd.copy()
            self.feet = self.legs(self.joint)
            self.prev_contact = contact_array(contacts)
            return self._output(gyro)
        if self.legs_restart:  # an episode's start (rearm): the leg odometry from here
            self.legs_restart = False
            self.servo = cmd.copy()
            self.joint = cmd.copy()
            self.feet = self.legs(self.joint)
            self.prev_contact = contact_array(contacts)
        # 1. servo set points and foot velocities in the trunk frame
        step = p.servo_speed * dt
        self.servo = self.servo + np.clip(cmd - self.servo, -step, step)
        self.joint = self.joint + dt / (p.joint_tau + dt) * (self.servo - self.joint)
        feet = self.legs(self.joint)
        feet_dot = (feet - self.feet) / dt
        self.feet = feet
        # 2. attitude
        q = self.q
        w, x, y, z = q
        up = np.array([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z])
        a_att = acc
        if p.lin_acc_comp > 0.0:  # the filter's own linear acceleration out of the specific force
            a_att = acc - p.lin_acc_comp * (quat_to_matrix(q).T @ self.lin_acc)
        e = np.cross(a_att / p.gravity, up)
        self.bg = self.bg - p.mahony_ki * dt * e
        omega = gyro - self.bg
        wc = omega + p.mahony_kp * e
        dq = (
            0.5
            * dt
            * np.array(
                [
                    -x * wc[0] - y * wc[1] - z * wc[2],
                    w * wc[0] + y * wc[2] - z * wc[1],
                    w * wc[1] - x * wc[2] + z * wc[0],
                    w * wc[2] + x * wc[1] - y * wc[0],
                ]
            )
        )
        q = q + dq
        self.q = q / np.linalg.norm(q)
        rot = quat_to_matrix(self.q)
        # 3. velocity predict
        f = np.eye(6)
        f[:3, 3:] = -rot * dt
        b = np.vstack([np.eye(3) * dt, np.zeros((3, 3))])
        u = (rot @ acc - np.array([0.0, 0.0, p.gravity])).reshape(3, 1)
        qn = np.diag([p.q_vel * dt] * 3 + [p.q_acc_bias * dt] * 3)
        v_prev = self.kf.x[:3, 0].copy()
        self.kf.predict(u=u, B=b, F=f, Q=qn)
        # 4. stance correction
        now = contact_array(contacts)
        stance = now & self.prev_contact
        self.prev_contact = now
        n = int(stance.sum())
        if n > 0:
            vb = -(feet_dot[stance] + np.cross(omega, feet[stance]))
            zm = (rot @ vb.mean(axis=0)).reshape(3, 1)
            self.kf.update(zm, R=np.eye(3) * (p.r_leg**2 / n), H=self.H)
        self.lin_acc = (self.kf.x[:3, 0] - v_prev) / dt
        return self._output(gyro)

    def _acting(self, cmd: np.ndarray) -> np.ndarray:
        """The command the servos act on this tick (servo_latency_ticks ago); records cmd."""
        lat = self.p.servo_latency_ticks
        if lat == 0:
            return cmd
        hist = self.cmd_hist  # newest last, at most lat of them
        acting = hist[0] if hist else cmd  # the oldest kept: lat ticks ago, or the first
        hist.append(cmd.copy())
        return acting

    def _output(self, gyro: np.ndarray) -> EstimatorOutput:
        rot = quat_to_matrix(self.q)
        v = self.kf.x[:3, 0]
        return EstimatorOutput(
            vel=rot.T @ v,
            gyro=gyro - self.bg,
            quat=self.q.copy(),
            acc_bias=self.kf.x[3:, 0].copy(),
            gyro_bias=self.bg.copy(),
        )
