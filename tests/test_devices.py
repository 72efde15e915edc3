"""The device models (rat_hil/devices) against their datasheets, the C drivers
(firmware/drivers through ctypes) against the models, and both against Adafruit's
CircuitPython drivers (issue 28, items 1 and 2)."""

from __future__ import annotations

import math
import random
import shutil

import numpy as np
import pytest

from rat_hil.bench.board.cortex_m4 import cortex_m4
from rat_hil.bench.board.faults import faults
from rat_hil.bench.board.reference import reference
from rat_hil.bench.board.rig import TickRunner, boot
from rat_hil.bench.board.traffic import traffic
from rat_hil.devices import driver_lib as dl
from rat_hil.devices import mpu6050 as mpu_mod
from rat_hil.devices import pca9685 as pca_mod
from rat_hil.devices.ads1x15 import ADS1x15
from rat_hil.devices.bus import BusStuck, I2CBus, Nack, transfer_bits
from rat_hil.devices.rig import ADS1X15_ADDR, MPU6050_ADDR, PCA9685_ADDR, make_rig

SEEDS = (1, 2, 3)


# ---- the models on their own ---------------------------------------------------------------
def test_pca9685_model_follows_the_datasheet() -> None:
    bus = I2CBus()
    pca = bus.attach(PCA9685_ADDR, pca_mod.PCA9685())
    assert isinstance(pca, pca_mod.PCA9685)
    assert bus.transfer(PCA9685_ADDR, b"\x00", 1) == b"\x11"  # power-up: asleep, all-call
    bus.write(PCA9685_ADDR, bytes([0xFE, 101]))  # prescale while asleep: taken
    assert pca.prescale == 101
    bus.write(PCA9685_ADDR, b"\x00\x00")  # wake, no auto-increment
    bus.write(PCA9685_ADDR, bytes([0xFE, 50]))  # prescale while awake: ignored
    assert pca.prescale == 101
    # without AI every byte of a burst lands in the same register
    bus.write(PCA9685_ADDR, bytes([0x06, 1, 2, 3, 4]))
    assert pca.reg[0x06:0x0A] == bytes([4, 0, 0, 0x10])
    bus.write(PCA9685_ADDR, bytes([0x00, pca_mod.AI]))
    bus.write(PCA9685_ADDR, bytes([0x06, 0, 0, 0x70, 0x01]))  # ON 0, OFF 0x170 = 368
    assert pca.pulse_counts(0) == 368
    assert pca.pulse_us(0) == 0.0  # the oscillator has not started yet (500 us)
    bus.delay_us(500)
    assert pca.pulse_us(0) == pytest.approx(368 * 102 / 25e6 * 1e6)
    bus.write(PCA9685_ADDR, bytes([0x09, 0x11]))  # full-off wins over the count
    assert pca.pulse_us(0) == 0.0
    bus.write(PCA9685_ADDR, bytes([0xFA, 0, 0x10, 0, 0]))  # ALL_LED: every channel full-on
    assert all(pca.pulse_counts(ch) == 4096 for ch in range(16))
    assert bus.transfer(PCA9685_ADDR, b"\xfa", 4) == b"\x00" * 4  # reads back zero
    bus.write(0x00, b"\x06")  # general-call software reset
    assert pca.reg[0] == 0x11 and pca.pulse_counts(0) == 0 and pca.prescale == 0x1E
    bus.write(PCA9685_ADDR, bytes([0x00, 0x10]))  # asleep: minimum prescale 3
    bus.write(PCA9685_ADDR, bytes([0xFE, 1]))
    assert pca.prescale == 3


def test_pca9685_model_restart_after_sleep() -> None:
    bus = I2CBus()
    pca = bus.attach(PCA9685_ADDR, pca_mod.PCA9685())
    assert isinstance(pca, pca_mod.PCA9685)
    bus.write(PCA9685_ADDR, bytes([0x00, pca_mod.AI]))
    bus.write(PCA9685_ADDR, bytes([0x06, 0, 0, 0x70, 0x01]))
    bus.delay_us(600)
    assert pca.pulse_us(0) > 0
    bus.write(PCA9685_ADDR, bytes([0x00, pca_mod.AI | pca_mod.SLEEP]))  # sleep while running
    bus.write(PCA9685_ADDR, bytes([0x00, pca_mod.AI]))
    bus.delay_us(600)
    assert bus.transfer(PCA9685_ADDR, b"\x00", 1)[0] & pca_mod.RESTART
    assert pca.pulse_us(0) == 0.0  # held off until RESTART
    bus.write(PCA9685_ADDR, bytes([0x00, pca_mod.AI | pca_mod.RESTART]))
    assert pca.pulse_us(0) > 0
    assert not bus.transfer(PCA9685_ADDR, b"\x00", 1)[0] & pca_mod.RESTART


def _mpu_bus(rate_div: int = 1) -> tuple[I2CBus, mpu_mod.MPU6050]:
    bus = I2CBus()
    mpu = mpu_mod.MPU6050()
    bus.attach(MPU6050_ADDR, mpu)
    bus.write(MPU6050_ADDR, bytes([0x6B, 0x01]))  # wake
    bus.write(MPU6050_ADDR, bytes([0x19, rate_div, 0x01, 0x18, 0x18]))  # 1 kHz / (1 + div)
    bus.write(MPU6050_ADDR, bytes([0x23, 0x78]))  # accel + gyro into the FIFO
    bus.write(MPU6050_ADDR, bytes([0x6A, 0x44]))  # FIFO on, reset
    return bus, mpu


def test_mpu6050_model_fifo_fills_at_the_sample_rate_and_overflows() -> None:
    bus, mpu = _mpu_bus(rate_div=1)  # 500 Hz, 12-byte frames
    assert mpu.rate_hz == 500.0
    bus.advance(0.1)
    count = bus.transfer(MPU6050_ADDR, b"\x72", 2)
    n = count[0] << 8 | count[1]
    assert n in (12 * 49, 12 * 50, 12 * 51)
    assert bus.transfer(MPU6050_ADDR, b"\x3a", 1)[0] & mpu_mod.INT_DATA_RDY
    assert bus.transfer(MPU6050_ADDR, b"\x3a", 1)[0] == 0  # cleared by the read
    # the FIFO holds 1024 bytes: 85.3 frames, 171 ms at 500 Hz
    bus.advance(0.3)
    assert bus.transfer(MPU6050_ADDR, b"\x3a", 1)[0] & mpu_mod.INT_FIFO_OFLOW
    count = bus.transfer(MPU6050_ADDR, b"\x72", 2)
    assert count[0] << 8 | count[1] == 1024
    assert len(mpu.fifo) % 12 != 0 or mpu.overflows >= 1  # frame boundaries slipped
    bus.write(MPU6050_ADDR, bytes([0x6A, 0x44]))  # FIFO_RESET
    assert bus.transfer(MPU6050_ADDR, b"\x72", 2) == b"\x00\x00"
    assert bus.transfer(MPU6050_ADDR, b"\x6a", 1) == b"\x40"  # the reset bit clears itself


def test_mpu6050_model_frames_hold_the_quantised_samples() -> None:
    bus, mpu = _mpu_bus()
    mpu.acc, mpu.gyro = (1.0, -2.0, 9.0), (0.5, -0.25, 3.0)
    bus.advance(0.0021)  # one sample
    frame = bus.transfer(MPU6050_ADDR, b"\x74", 12)
    words = [int.from_bytes(frame[i : i + 2], "big", signed=True) for i in range(0, 12, 2)]
    assert words[:3] == [round(v / 9.80665 * 2048) for v in mpu.acc]
    assert words[3:] == [round(math.degrees(v) * 16.4) for v in mpu.gyro]
    mpu.gyro = (40.0, 0.0, 0.0)  # beyond +-2000 deg/s: saturates
    bus.advance(0.002)
    frame = bus.transfer(MPU6050_ADDR, b"\x74", 12)
    assert int.from_bytes(frame[6:8], "big", signed=True) == 32767
    bus.write(MPU6050_ADDR, bytes([0x6B, 0x80]))  # DEVICE_RESET: power-up values
    assert bus.transfer(MPU6050_ADDR, b"\x6b", 1) == b"\x40"
    assert bus.transfer(MPU6050_ADDR, b"\x75", 1) == b"\x68"


@pytest.mark.parametrize("part", ["ADS1015", "ADS1115"])
def test_ads1x15_model_single_shot(part: str) -> None:
    bus = I2CBus()
    adc = ADS1x15(part=part, volts=(0.25, 1.0, -0.5, 3.0))
    bus.attach(ADS1X15_ADDR, adc)
    assert bus.transfer(ADS1X15_ADDR, b"\x01", 2) == b"\x85\x83"  # power-up config
    cfg = 0x8000 | (0b101 << 12) | (0b010 << 9) | 0x0100 | (0b111 << 5) | 0x3  # AIN1, 2.048 V
    bus.write(ADS1X15_ADDR, bytes([0x01, cfg >> 8, cfg & 0xFF]))
    assert not bus.transfer(ADS1X15_ADDR, b"\x01", 2)[0] & 0x80  # converting
    bus.advance(adc.conversion_s())
    assert bus.transfer(ADS1X15_ADDR, b"\x01", 2)[0] & 0x80  # done
    raw = int.from_bytes(bus.transfer(ADS1X15_ADDR, b"\x00", 2), "big", signed=True)
    assert raw == (16000 if part == "ADS1115" else 1000 << 4)  # 1.0 V of +-2.048 V
    cfg = (cfg & ~(0b111 << 12)) | (0b111 << 12)  # AIN3: 3 V saturates
    bus.write(ADS1X15_ADDR, bytes([0x01, cfg >> 8, cfg & 0xFF]))
    bus.advance(adc.conversion_s())
    raw = int.from_bytes(bus.transfer(ADS1X15_ADDR, b"\x00", 2), "big", signed=True)
    assert raw == (32767 if part == "ADS1115" else 2047 << 4)


def test_bus_faults_and_time() -> None:
    bus = I2CBus(speed_hz=100_000.0)
    bus.attach(PCA9685_ADDR, pca_mod.PCA9685())
    t0 = bus.t_s
    bus.transfer(PCA9685_ADDR, b"\x00", 1)
    assert bus.t_s - t0 == pytest.approx(transfer_bits(1, 1) / 100_000.0)
    assert transfer_bits(1, 1) == 9 * 4 + 3  # two addresses, two data bytes, S, Sr, P
    bus.transfer(PCA9685_ADDR)  # a probe: the address alone, acknowledged
    assert transfer_bits(0, 0) == 9 + 2 and bus.log[-1].wire_bytes == 1
    with pytest.raises(Nack):
        bus.transfer(0x41, b"\x00", 1)  # nobody there
    bus.inject_nack(2, addr=PCA9685_ADDR)
    for _ in range(2):
        with pytest.raises(Nack):
            bus.transfer(PCA9685_ADDR, b"\x00", 1)
    bus.transfer(PCA9685_ADDR, b"\x00", 1)
    bus.inject_nack(duration_s=0.01)
    with pytest.raises(Nack):
        bus.transfer(PCA9685_ADDR, b"\x00", 1)
    bus.advance(0.01)
    bus.transfer(PCA9685_ADDR, b"\x00", 1)
    bus.inject_stuck(recoverable=True)
    with pytest.raises(BusStuck):
        bus.transfer(PCA9685_ADDR, b"\x00", 1)
    assert bus.recover()
    bus.transfer(PCA9685_ADDR, b"\x00", 1)
    bus.inject_stuck(recoverable=False)
    assert not bus.recover()
    with pytest.raises(BusStuck):
        bus.transfer(PCA9685_ADDR, b"\x00", 1)


# ---- the C drivers against the models ------------------------------------------------------
def test_c_struct_mirrors_match() -> None:
    dl.load()  # raises if a ctypes mirror's size differs from C's


@pytest.mark.parametrize("seed", SEEDS)
def test_pwm_driver_init_channel_map_and_pulses(seed: int) -> None:
    rng = random.Random(seed)
    rig = make_rig(adc=None)
    drv = dl.Drivers(rig.bus)
    channels = rng.sample(range(16), 8)
    lo = [rng.randint(600, 1200) for _ in range(8)]
    hi = [rng.randint(1800, 2400) for _ in range(8)]
    assert drv.init_pwm(channels=channels, min_us=lo, max_us=hi) == dl.OK
    assert rig.pca.prescale == 101 and drv.pwm.prescale == 101
    assert rig.pca.reg[0] == pca_mod.AI and rig.pca.reg[1] == 0x04
    assert not any(rig.pca.pulses_us())  # full-off after init
    for _ in range(5):
        pulses = [rng.choice([0, rng.randint(400, 2600)]) for _ in range(8)]
        n0 = len(rig.bus.log)
        assert drv.pwm_write(pulses) == dl.OK
        bursts = [x for x in rig.bus.log[n0:] if x.addr == PCA9685_ADDR and len(x.wr) > 2]
        assert len(bursts) == 1  # every channel in one auto-increment burst
        got = rig.pca.pulses_us()
        for k in range(8):
            want = 0 if pulses[k] == 0 else min(max(pulses[k], lo[k]), hi[k])
            assert got[channels[k]] == pytest.approx(want, abs=rig.pca.count_us / 2 + 1e-6)
        for ch in set(range(16)) - set(channels):
            assert got[ch] == 0.0


@pytest.mark.parametrize(("pwm_hz", "osc_hz"), [(50.0, 25e6), (60.0, 26.2e6), (333.0, 25e6)])
def test_pwm_driver_other_rates(pwm_hz: float, osc_hz: float) -> None:
    rig = make_rig(adc=None)
    rig.pca.osc_hz = osc_hz  # the C driver told the real oscillator (calibrated)
    drv = dl.Drivers(rig.bus)
    assert drv.init_pwm(pwm_hz=pwm_hz, osc_hz=osc_hz) == dl.OK
    assert rig.pca.prescale == round(osc_hz / (4096 * pwm_hz)) - 1
    assert drv.pwm_write([1500] * 8) == dl.OK
    assert rig.pca.pulse_us(0) == pytest.approx(1500, abs=rig.pca.count_us / 2)


def test_pwm_driver_refuses_after_a_chip_reset_until_reinit() -> None:
    rig = make_rig(adc=None)
    drv = dl.Drivers(rig.bus)
    drv.init_pwm()
    assert drv.pwm_write([1500] * 8) == dl.OK
    rig.pca.power_on_reset()
    assert drv.pwm_write([1500] * 8) == dl.E_DEVICE_RESET
    n0 = len(rig.bus.log)
    assert drv.pwm_write([1500] * 8) == dl.E_NOT_READY
    assert len(rig.bus.log) == n0  # not a single transfer
    assert not any(rig.pca.pulses_us())
    assert drv.lib.ratdrv_pca9685_reinit(drv.pwm) == dl.OK
    assert drv.pwm_write([1500] * 8) == dl.OK and rig.pca.pulse_us(0) > 0


@pytest.mark.parametrize("seed", SEEDS)
def test_imu_driver_averages_the_ticks_fifo_frames(seed: int) -> None:
    rng = np.random.default_rng(seed)
    amp, freq, phase = rng.uniform(1, 50, 6), rng.uniform(1, 40, 6), rng.uniform(0, 6, 6)
    pushed: list[tuple[list[float], list[float]]] = []

    def source(t: float) -> tuple[list[float], list[float]]:
        v = amp * np.sin(2 * np.pi * freq * t + phase)
        acc, gyro = list(v[:3] / 4), list(v[3:] / 20)  # within +-16 g, +-2000 deg/s
        pushed.append((acc, gyro))
        return acc, gyro

    rig = make_rig(adc=None)
    rig.mpu.source = source
    drv = dl.Drivers(rig.bus)
    assert drv.init_imu() == dl.OK
    rate = drv.lib.ratdrv_mpu6050_rate_hz(dl.ct.byref(drv.imu.cfg))
    assert rate == pytest.approx(500.0)
    assert rig.mpu.rate_hz == 500.0 and rig.mpu.reg[0x1C] == 0x18 and rig.mpu.reg[0x1B] == 0x18
    rig.bus.advance(1 / 60)
    drv.imu_read()  # frames from before the driver's FIFO reset are gone: start after it
    read = len(pushed) - len(rig.mpu.fifo) // 12
    for _ in range(20):
        rig.bus.advance(1 / 60)
        rc, s = drv.imu_read()
        assert rc == dl.OK and 8 <= s.n_frames <= 10  # 1/60 s + the read's own bus time
        frames = pushed[read : read + s.n_frames]  # the FIFO hands them out in order
        read += s.n_frames
        raws = [rig.mpu.raw(a, g) for a, g in frames]
        acc = np.mean([r[0] for r in raws], axis=0) * 9.80665 / 2048
        gyro = np.radians(np.mean([r[2] for r in raws], axis=0) / 16.4)
        assert np.allclose(s.acc, acc, rtol=1e-5, atol=1e-5)
        assert np.allclose(s.gyro, gyro, rtol=1e-5, atol=1e-6)


def test_imu_driver_overflow_detected_and_recovered() -> None:
    rig = make_rig(adc=None)
    drv = dl.Drivers(rig.bus)
    drv.init_imu()
    rig.bus.advance(0.25)  # read too slowly: > 1024 bytes
    rc, s = drv.imu_read()
    assert rc == dl.E_FIFO_OVERFLOW and s.n_frames == 0 and drv.imu.overflows == 1
    assert len(rig.mpu.fifo) < 12  # reset
    rig.bus.advance(1 / 60)
    rc, s = drv.imu_read()
    assert rc == dl.OK and s.n_frames in (8, 9)
    assert s.acc[2] == pytest.approx(9.80665, abs=0.005)


def test_imu_driver_wrong_who_am_i() -> None:
    rig = make_rig(adc=None)
    rig.mpu.who_am_i = 0x70
    drv = dl.Drivers(rig.bus)
    assert drv.init_imu() == dl.E_WHO_AM_I
    assert drv.imu.who_am_i_read == 0x70 and not drv.imu.ready
    assert drv.init_imu(who_am_i=0x70) == dl.OK  # a register-compatible part, named


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("part", ["ADS1015", "ADS1115"])
@pytest.mark.parametrize("schedule", [dl.ADS_SINGLE_SHOT, dl.ADS_CONTINUOUS])
def test_adc_driver_reads_the_four_feet(seed: int, part: str, schedule: int) -> None:
    rng = random.Random(seed)
    volts = [rng.uniform(0.0, 2.0) for _ in range(4)]
    rig = make_rig(adc=part)
    assert rig.adc is not None
    rig.adc.volts = volts
    drv = dl.Drivers(rig.bus)
    assert drv.init_adc(dl.ADS1015 if part == "ADS1015" else dl.ADS1115, schedule) == dl.OK
    lsb = 2.048 / (2048 if part == "ADS1015" else 32768)
    seen = 0
    for tick in range(4):
        rig.bus.advance(1 / 60)
        assert drv.adc_read() == dl.OK
        fresh = int(drv.adc.fresh)
        assert fresh == (0x0F if schedule == dl.ADS_SINGLE_SHOT else 1 << tick)
        seen |= fresh
    assert seen == 0x0F
    assert list(drv.adc.volts) == pytest.approx(volts, abs=lsb / 2 + 1e-6)


def test_gpio_feet_debounce() -> None:
    rig = make_rig(adc=None)
    drv = dl.Drivers(rig.bus, gpio_levels=[1, 1, 1, 1])
    assert drv.init_gpio_feet(active_low=0x0F, n_debounce=3) == dl.OK
    bounces = [0, 1, 0, 0, 0, 1, 0, 1, 1, 1, 1]
    contacts = []
    for level in bounces:
        drv.gpio_levels[2] = level
        drv.lib.ratdrv_gpio_feet_read(dl.ct.byref(drv.feet))
        contacts.append((int(drv.feet.contacts) >> 2) & 1)
    # the integrator (0..3): pressed at 3, released at 0; the one-tick bounces never show
    assert contacts == [0, 0, 0, 0, 1, 1, 1, 1, 1, 0, 0]


def test_board_drives_nothing_before_arm_and_switches_off_on_disarm() -> None:
    rig, drv = boot()
    run = TickRunner(rig, drv)
    for _ in range(5):
        r = run.tick([1500] * 8, armed=False)
        assert r["sample"].valid
        assert not any(rig.pca.pulses_us())
    leds = [x for x in rig.bus.log if x.addr == PCA9685_ADDR and x.wr[:1] == b"\x06"]
    assert leds == []  # no channel write at all while disarmed
    run.tick([1500] * 8, armed=True)
    assert rig.pca.pulse_us(0) == pytest.approx(1500, abs=2.1)
    run.tick([1500] * 8, armed=False)
    assert not any(rig.pca.pulses_us())  # off in the disarming tick


def test_board_oe_line_enables_outputs_only_while_armed() -> None:
    rig, drv = boot(oe=True)
    run = TickRunner(rig, drv)
    run.tick([1500] * 8, armed=False)
    assert rig.pca.oe_high
    run.tick([1500] * 8, armed=True)
    assert not rig.pca.oe_high and rig.pca.pulse_us(0) > 0
    run.tick([1500] * 8, armed=False)
    assert rig.pca.oe_high


def test_fault_cases_end_where_documented() -> None:
    cases = {c["fault"]: c for c in faults()}
    assert set(cases) >= {
        "nack_storm",
        "stuck_bus_recoverable",
        "stuck_bus_hard",
        "fifo_overflow",
        "pca9685_reset_mid_run",
        "wrong_who_am_i_at_boot",
    }
    storm = cases["nack_storm"]
    assert storm["safe_after_ticks"] == 15 and storm["ended"]["reason"] == "bad_ticks"
    assert storm["ended"]["servo_outputs"] == "full-off"  # once the bus is back
    soft = cases["stuck_bus_recoverable"]
    assert soft["safe_after_ticks"] is None and soft["ended"]["bad_ticks_total"] == 1
    hard = cases["stuck_bus_hard"]
    assert hard["ended"]["board_safe"] and hard["ended"]["last_error"] == "bus_stuck"
    # over a dead bus the chip keeps the last pulses; the OE line stops them at once
    assert hard["ended"]["servo_outputs"] == "driven" and hard["ticks_safe_but_servos_driven"] > 0
    for case in (hard, storm):
        assert case["with_oe_line"]["ticks_safe_but_servos_driven"] == 0
        assert case["with_oe_line"]["servo_outputs"] == "full-off"
    fifo = cases["fifo_overflow"]
    assert fifo["ended"]["imu_faults"] == {"fifo_overflow": 1} and not fifo["ended"]["board_safe"]
    assert fifo["valid_samples_after"] == fifo["ticks_after_injection"] - 1
    reset = cases["pca9685_reset_mid_run"]
    assert reset["safe_after_ticks"] == 1 and reset["ended"]["reason"] == "pwm_reset"
    assert reset["ended"]["servo_outputs"] == "full-off"
    assert reset["channel_writes_after_reset"] == 0
    assert reset["recover_while_disarmed"] == "ok"
    assert reset["after_recover"]["servo_outputs"] == "driven"
    who = cases["wrong_who_am_i_at_boot"]
    assert who["state_at_boot"] == {
        "board_safe": True,
        "reason": "imu_init",
        "last_error": "who_am_i",
    }
    assert who["ended"]["servo_outputs"] == "full-off" and who["valid_samples_after"] == 0


def test_traffic_per_tick() -> None:
    rows = {(r["feet"], r["i2c_khz"]): r for r in traffic(ticks=30)}
    r = rows[("gpio_switches", 400.0)]
    # MODE1 check (4) + one burst (1 + 1 + 32): 38; the MPU-6050: INT_STATUS (4),
    # FIFO_COUNT (5), FIFO (3 + 12 per frame at 500 / 60 frames per tick)
    assert r["i2c_bytes_per_tick_by_device"]["pca9685"] == 38
    assert r["i2c_bytes_per_tick_by_device"]["mpu6050"] == pytest.approx(12 + 100, abs=0.5)
    for row in rows.values():
        if row["i2c_khz"] == 400.0:
            assert row["late_ticks"] == 0 and row["i2c_bus_ms_per_tick_max"] < 16.7 / 2
            assert row["valid_samples"] == row["ticks"]


# ---- Adafruit's drivers -----------------------------------------------------------------------
def test_adafruit_drivers_agree_with_the_models_and_the_c_drivers() -> None:
    ref = reference(seeds=SEEDS)
    assert ref["pca9685"]["agree"], ref["pca9685"]
    assert ref["mpu6050"]["agree"], ref["mpu6050"]
    assert ref["ads1x15"]["agree"], ref["ads1x15"]
    assert ref["pca9685"]["cases"] == 8 * len(SEEDS)


def test_adafruit_pca9685_prescale_write_while_awake_is_ignored() -> None:
    import adafruit_pca9685

    from rat_hil.devices.circuitpython import BusioI2C, sleeping

    rig = make_rig(adc=None)
    with sleeping(rig.bus, adafruit_pca9685):
        pca = adafruit_pca9685.PCA9685(BusioI2C(rig.bus))  # reset(): MODE1 = 0, awake
        pca.prescale_reg = 50  # the chip ignores it while awake
        assert pca.prescale_reg == 0x1E
        pca.frequency = 50  # Adafruit's sequence: sleep, prescale, wake, restart
    assert rig.pca.prescale == 121 and pca.frequency == pytest.approx(50.0, rel=0.01)


def test_adafruit_probe_sees_missing_devices() -> None:
    import adafruit_mpu6050

    from rat_hil.devices.circuitpython import BusioI2C

    rig = make_rig(adc=None)
    del rig.bus.devices[MPU6050_ADDR]
    with pytest.raises(ValueError, match="No I2C device"):
        adafruit_mpu6050.MPU6050(BusioI2C(rig.bus))


@pytest.mark.skipif(
    shutil.which("arm-none-eabi-gcc") is None, reason="needs gcc-arm-none-eabi (Debian)"
)
def test_drivers_build_for_the_cortex_m4f_without_globals() -> None:
    """The firmware's Cortex-M4F toolchain and flags (-Werror): no static RAM, small."""
    cm = cortex_m4()
    assert cm is not None
    assert set(cm["objects"]) == {
        "ratdrv_i2c",
        "ratdrv_pca9685",
        "ratdrv_mpu6050",
        "ratdrv_ads1x15",
        "ratdrv_gpio_feet",
        "ratdrv_board",
    }
    assert cm["static_ram_bytes_total"] == 0
    assert 1000 < cm["flash_bytes_total"] < 8 * 1024
    assert cm["caller_ram_bytes_board_with_adc"] < 1024
