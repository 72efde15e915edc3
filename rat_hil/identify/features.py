"""What the fit compares between a robot's log and the twin's replay of it: statistics over
short windows that survive chaotic contact (issue 30, item 2), grouped by what they carry.

- "steps": the IMU's response to each large servo step, tick by tick over the step's own
  window, minus the reading just before it (a step from standing repeats; its onset carries
  the latency, its shape the stiffness, speed and torque against the mass);
- "small_steps": the same for the small steps (the dead band: a step inside it does nothing);
- "stand": the accelerometer's mean while standing (the trunk's tilt: the centre of mass);
- "window_std": the standard deviation of each IMU axis over 0.5 s windows of the chirps and
  gaits (how hard the trunk shakes, not when);
- "spectra": log band powers of each IMU axis over 1 s windows of the chirps and gaits;
- "contacts": per trot, each foot's duty factor and contact timing (when in the commanded
  stride it is down), and the stride frequency its contacts show.

A gait's trajectory diverges between robot and twin within a stride or two (contact is
chaotic), so nothing but the step responses is compared sample by sample.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from rat_hil.identify.excitation import Segment

WINDOW_S = 0.5
SPECTRUM_S = 1.0
#: band edges of the spectra, Hz (the tick rate's Nyquist is 30 Hz)
BANDS_HZ = (0.4, 1.5, 3.0, 6.0, 12.0, 30.0)
#: the IMU's white-noise level per tick sample taken as the spectra's floor (m/s^2, rad/s):
#: a few times the BMI088's, for a noisier part or a vibrating frame
NOISE_FLOOR = (0.05, 0.01)
#: a step response is compared over this long from the step (its onset: what follows is
#: settling, where a foot's slip makes it chaotic)
STEP_WINDOW_S = 0.25
#: each group's loss is the mean over its items (step transitions, windows, trots) of their
#: mean squared scaled residual, leaving out the worst TRIM of them: the few a chaotic contact
#: (a slip, a stumble) sends elsewhere in one twin and not in the other
TRIM = 0.25
#: the groups' weights in the total: the step responses are the sharp evidence, the shaking
#: statistics and the contacts the chaotic ones
WEIGHTS = {
    "steps": 1.0,
    "small_steps": 1.0,
    "stand": 1.0,
    "window_std": 0.5,
    "spectra": 0.5,
    "contacts": 0.3,
}
#: floors of each group's scale (the IMU's noise, the contact's resolution): a group whose
#: measured signal is below its floor is judged against the floor, not against noise
FLOORS = {
    "steps": 0.05,
    "small_steps": 0.02,
    "stand": 0.05,
    "window_std": 0.02,
    "spectra": 0.3,
    "contacts": 0.1,
}
GROUPS = tuple(FLOORS)


@dataclass
class Trace:
    """Per-tick readings (logged, or of the twin's replay), aligned with the log's ticks."""

    acc: np.ndarray  # (T, 3)
    gyro: np.ndarray  # (T, 3)
    contact: np.ndarray  # (T, 4)

    @property
    def imu(self) -> np.ndarray:
        return np.hstack([self.acc, self.gyro])


def _span(seg: Segment, first: int, n_step: int, total: int) -> tuple[int, int]:
    a, b = seg.ticks(n_step)
    return min(first + a, total), min(first + b, total)


def _windows(a: int, b: int, n: int) -> Iterable[tuple[int, int]]:
    for s in range(a, b - n + 1, n):
        yield s, s + n


def features(
    tr: Trace, segments: Iterable[Segment], first: int, n_step: int, tick_hz: float
) -> dict[str, list[np.ndarray]]:
    """The feature items of one trace, by group (the same layout for a log and its replay)."""
    imu = tr.imu
    total = imu.shape[0]
    out: dict[str, list[np.ndarray]] = {g: [] for g in GROUPS}
    w = max(2, round(WINDOW_S * tick_hz))
    ws = max(4, round(SPECTRUM_S * tick_hz))
    freqs = np.fft.rfftfreq(ws, 1.0 / tick_hz)
    hann = np.hanning(ws)
    band_idx = [
        np.flatnonzero((freqs >= lo) & (freqs < hi))
        for lo, hi in zip(BANDS_HZ[:-1], BANDS_HZ[1:], strict=True)
    ]
    # a band's power never reads below what white noise of NOISE_FLOOR puts in it, so that
    # a quiet band compares the same on a noisy robot and on the noiseless replay
    sigma = np.array([NOISE_FLOOR[0]] * 3 + [NOISE_FLOOR[1]] * 3)
    floor = np.array([[len(i) * ws * float(np.mean(hann**2))] for i in band_idx]) * sigma**2
    for seg in segments:
        a, b = _span(seg, first, n_step, total)
        if b - a < 2:
            continue
        if seg.kind == "step":
            # both transitions (out to the step, back to neutral), each over its onset
            # window from the reading just before it: from standing, these repeat
            n = round(STEP_WINDOW_S * tick_hz)
            small = abs(float(seg.data.get("amplitude", 1.0))) < 0.1
            for t0 in (a, a + (b - a) // 2):
                base = imu[max(t0 - 2, 0) : t0].mean(axis=0) if t0 > 0 else imu[t0]
                resp = imu[t0 : min(t0 + n, b)] - base
                out["small_steps" if small else "steps"].append(resp.ravel())
        elif seg.kind == "stand":
            out["stand"].append(tr.acc[a:b].mean(axis=0))
        else:  # chirp, gait
            for s, e in _windows(a, b, w):
                out["window_std"].append(imu[s:e].std(axis=0))
            for s, e in _windows(a, b, ws):
                x = imu[s:e] - imu[s:e].mean(axis=0)
                p = np.abs(np.fft.rfft(x * hann[:, None], axis=0)) ** 2
                bands = np.array([p[i].sum(axis=0) for i in band_idx])  # (bands, 6)
                out["spectra"].append(np.log10(bands + floor).ravel())
            if seg.kind == "gait":
                out["contacts"].append(_contacts(tr.contact[a:b], seg, tick_hz))
        if seg.kind == "stand" and seg.start > 0:
            out["stand"].pop()  # only the first stand: later ones stand where the trot left it
    return out


def _contacts(c: np.ndarray, seg: Segment, tick_hz: float) -> np.ndarray:
    """One trot's contact statistics: per foot its duty factor and when in the commanded
    stride it is down (the contact-weighted mean of the stride phase, cos and sin), and the
    stride frequency the feet show (the per-foot contact spectra's peak) over the commanded
    one. Touchdown counts are left out: a foot that chatters on the ground makes them chaotic."""
    f = float(seg.data.get("frequency", 1.0))
    n = c.shape[0]
    theta = 2 * math.pi * f * np.arange(n) / tick_hz
    down = np.maximum(c.sum(axis=0), 1.0)
    ph = np.concatenate(
        [
            (c * np.cos(theta)[:, None]).sum(axis=0) / down,
            (c * np.sin(theta)[:, None]).sum(axis=0) / down,
        ]
    )
    z = c - c.mean(axis=0)
    spec = (np.abs(np.fft.rfft(z * np.hanning(n)[:, None], axis=0)) ** 2).sum(axis=1)
    freqs = np.fft.rfftfreq(n, 1.0 / tick_hz)
    ok = freqs >= 0.3
    stride = float(freqs[ok][np.argmax(spec[ok])]) / f if spec[ok].max() > 0 else 0.0
    return np.concatenate([c.mean(axis=0), ph / 2.0, [min(stride, 3.0) / 4.0]])


def scales(measured: dict[str, list[np.ndarray]]) -> dict[str, float]:
    """Each group's scale: the RMS of the measured step responses and shaking statistics (the
    size of what the log shows), floored (FLOORS); the standing tilt, spectra (log powers) and
    contacts (fractions) are compared in their own units against the floor."""
    out = {}
    for g, items in measured.items():
        v = np.concatenate(items) if items else np.zeros(0)
        rms = (
            float(np.sqrt(np.mean(v**2)))
            if v.size and g in ("steps", "small_steps", "window_std")
            else 0.0
        )
        out[g] = max(rms, FLOORS[g])
    return out


def group_losses(
    sim: dict[str, list[np.ndarray]],
    measured: dict[str, list[np.ndarray]],
    scale: dict[str, float],
    untrimmed: Iterable[str] = (),
) -> dict[str, float]:
    """Per group: the trimmed mean (TRIM; the `untrimmed` groups: the mean) over its items of
    their mean squared scaled residual, times the group's weight (0 where a group is empty)."""
    whole = set(untrimmed)
    out = {}
    for g, m in measured.items():
        s = sim.get(g, [])
        if not m:
            out[g] = 0.0
            continue
        if len(s) != len(m) or any(a.shape != b.shape for a, b in zip(s, m, strict=False)):
            out[g] = float("inf")
            continue
        per = np.sort(
            [float(np.mean(((a - b) / scale[g]) ** 2)) for a, b in zip(s, m, strict=True)]
        )
        trim = 0.0 if g in whole else TRIM
        keep = max(1, int(math.ceil(len(per) * (1.0 - trim))))
        out[g] = WEIGHTS[g] * float(per[:keep].mean())
    return out
