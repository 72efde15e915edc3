"""docs/results/board.md from the board benchmark's record (board.json)."""

from __future__ import annotations

import textwrap
from typing import Any

from rat_hil.bench.board.rig import TICK_MS


def _traffic_summary(rows: list[dict[str, Any]]) -> list[str]:
    at400 = [r for r in rows if r["i2c_khz"] == 400]
    at100 = [r for r in rows if r["i2c_khz"] == 100]
    late100 = sorted(r["feet"] for r in at100 if r["late_ticks"])
    fit100 = [100 * r["i2c_bus_share_of_tick_max"] for r in at100 if not r["late_ticks"]]
    bus400 = max(r["i2c_bus_ms_per_tick_max"] for r in at400)
    text = (
        f"At 400 kHz every set-up fits: at most {bus400:.1f}"
        f" ms of bus time ({100 * max(r['i2c_bus_share_of_tick_max'] for r in at400):.0f} % of the"
        f" tick), at most {max(r['i2c_tick_busy_ms_max'] for r in at400):.1f} ms with the"
        " single-shot ADC's conversion waits (other work can run during those)."
    )
    if late100:
        text += (
            f" At 100 kHz {', '.join(late100)} do not fit (every tick late, the FIFO backlog grows)"
        )
    if fit100:
        text += f" and the others take {min(fit100):.0f}-{max(fit100):.0f} % of the tick"
    text += ": the bus runs at 400 kHz (the MPU-6050's maximum; docs/hardware.md)."
    dev = at400[0]["i2c_bytes_per_tick_by_device"]
    text += (
        " The estimate in shared/twin-facts.md was 34 bytes for the servo burst and 96 bytes"
        f" plus the count for eight FIFO frames; counted here: {dev['pca9685']:.0f} for the"
        " PCA9685 (the 34-byte burst and the 4-byte MODE1 check) and"
        f" {dev['mpu6050']:.0f} for the MPU-6050 (8.3 frames of 12 bytes at 500 Hz, the"
        " FIFO read's 3 bytes of addressing, INT_STATUS 4, FIFO_COUNT 5)."
    )
    return textwrap.wrap(text, 92)


def markdown(data: dict[str, Any]) -> str:
    lines = [
        "# The board's drivers: I2C traffic per tick, agreement with Adafruit's drivers, faults",
        "",
        "The C drivers of firmware/drivers (PCA9685, MPU-6050, ADS1015/ADS1115 or GPIO feet,",
        "the board) run through ctypes against the register models of rat_hil/devices on the",
        "simulated I2C bus, armed, 8 servos at 1500 us, MPU-6050 at 500 Hz (DLPF 94 Hz,",
        "SMPLRT_DIV 1), FIFO with accel + gyro (12-byte frames). Bytes are on the wire",
        "(address bytes included); bus time counts 9 SCL periods per byte and 1 per START,",
        'repeated START and STOP; "busy" is the tick\'s whole I2C work from the first',
        f"transfer to the last, the ADC's conversion waits included. One tick is {TICK_MS:.1f} ms.",
        "",
        "## I2C per tick",
        "",
        "| feet | kHz | bytes/tick mean (max) | PCA9685 / MPU-6050 / ADC bytes |"
        " bus ms mean (max) | busy ms max | share of tick (bus, max) | late ticks |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in data["traffic"]:
        d = r["i2c_bytes_per_tick_by_device"]
        lines.append(
            f"| {r['feet']} | {r['i2c_khz']:.0f} | {r['i2c_bytes_per_tick_mean']:.1f} "
            f"({r['i2c_bytes_per_tick_max']}) | {d.get('pca9685', 0):.0f} / "
            f"{d.get('mpu6050', 0):.1f} / {d.get('ads1x15', 0):.0f} | "
            f"{r['i2c_bus_ms_per_tick_mean']:.2f} ({r['i2c_bus_ms_per_tick_max']:.2f}) | "
            f"{r['i2c_tick_busy_ms_max']:.2f} | {100 * r['i2c_bus_share_of_tick_max']:.0f} % | "
            f"{r['late_ticks']} |"
        )
    lines += [
        "",
        '"late ticks": ticks whose start the previous tick\'s I2C work had already passed',
        "(the drivers run back to back here; a real loop would drop or delay frames).",
        "",
        *_traffic_summary(data["traffic"]),
        "",
        "## Agreement with Adafruit's CircuitPython drivers (`reference`)",
        "",
    ]
    ref = data["reference"]
    if ref is None:
        lines.append("Not run: Adafruit's libraries are not installed (the [test] extra).")
    else:
        p, m, a = ref["pca9685"], ref["mpu6050"], ref["ads1x15"]
        lines += [
            f"Libraries: {', '.join(f'{k} {v}' for k, v in ref['library_versions'].items())};"
            f" seeds {ref['seeds']}. Agree: **{ref['agree']}**.",
            "",
            f"- PCA9685: Adafruit's `frequency = 60` writes prescale {p['adafruit_prescale']}, "
            f"the C driver {p['c_prescale']}; Adafruit reads back "
            f"{p['c_frequency_readback_hz']:.3f} Hz from the C driver's chip. "
            f"{p['cases']} random pulses written by the C driver read by Adafruit's "
            f"`duty_cycle` as the same counts, and written by Adafruit as the same pulse: "
            f"{p['mismatches']} mismatches.",
            f"- MPU-6050: Adafruit reads the C driver's configuration as "
            f"{m['adafruit_reads_c_config']}; over {m['cases']} random constant inputs the C "
            f"driver's FIFO mean, Adafruit's read of the data registers and Adafruit's own "
            f"set-up differ by at most {m['max_acc_diff_m_s2']:.2e} m/s^2 and "
            f"{m['max_gyro_diff_rad_s']:.2e} rad/s (one LSB: {m['acc_lsb_m_s2']:.4f} m/s^2, "
            f"{m['gyro_lsb_rad_s']:.5f} rad/s).",
            f"- ADS1115 / ADS1015 (+-2.048 V, 860 / 3300 SPS): {a['cases']} conversions of "
            f"random inputs by Adafruit's `AnalogIn.value` and the C driver: {a['mismatches']} "
            f"mismatches; the config words equal: {a['config_words_equal']}.",
        ]
    lines += [
        "",
        "## Fault cases (`faults`)",
        "",
        "Each injected into a running, armed board (10 ticks in), max_bad_ticks 15.",
        "",
        "| fault | injected | valid samples after | safe after (ticks) | ticks safe, servos"
        " still driven (with the OE line) | ended: safe, reason, last error |"
        " servo outputs at the end (with the OE line) |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in data["faults"]:
        e, w = c["ended"], c["with_oe_line"]
        lines.append(
            f"| {c['fault']} | {c['injected']} | {c['valid_samples_after']} / "
            f"{c['ticks_after_injection']} | {c['safe_after_ticks']} | "
            f"{c['ticks_safe_but_servos_driven']} ({w['ticks_safe_but_servos_driven']})"
            f" | {e['board_safe']}, "
            f"{e['reason']}, {e['last_error']} | {e['servo_outputs']} "
            f"({w['servo_outputs']}) |"
        )
    lines += [
        "",
        "While the bus is dead (a NACK storm, SDA stuck for good) the board reaches its safe",
        'state but cannot tell the PCA9685 so: the chip keeps the last pulses ("ticks safe,',
        'servos still driven") until a transfer gets through, which then switches every',
        "channel full-off. Only a line outside the bus stops them at once: the PCA9685's OE",
        "pin on a GPIO with a pull-up, which the board drives (`ratdrv_board_cfg_t.output_enable`:",
        "off until the first good write after ARM, off in the safe state and when disarmed);",
        "the figures in brackets are the same cases with that line wired (docs/hardware.md).",
    ]
    if data.get("cortex_m4"):
        cm = data["cortex_m4"]
        lines += [
            "",
            "## Cortex-M4F (arm-none-eabi-gcc -Os)",
            "",
            f"Flash {cm['flash_bytes_total']} bytes for all drivers, static RAM "
            f"{cm['static_ram_bytes_total']} bytes (every state is the caller's); one board "
            f"with the ADC needs {cm['caller_ram_bytes_board_with_adc']} bytes of caller RAM "
            f"({', '.join(f'{k} {v}' for k, v in cm['state_bytes'].items())}).",
            "",
            "| object | flash bytes |",
            "|---|---|",
            *(f"| {k} | {v['flash_bytes']} |" for k, v in cm["objects"].items()),
        ]
    lines += _ports_markdown(data)
    return "\n".join(lines)


def _instructions_markdown(ins: dict[str, Any] | None) -> list[str]:
    if not ins:
        return []
    cc, cal = ins["counter_check"], ins["calibration"]

    def s(st: dict[str, float]) -> str:
        return f"{st['mean']:.0f} ({st['p50']:.0f}, {st['min']:.0f}, {st['max']:.0f})"

    lines = [
        "",
        "## Instructions per tick on the Cortex-M4F (`cortex_m4_instructions`)",
        "",
        f"`{ins['command']}` ({ins['date']}): {ins['image']['target']} "
        "(ports/qemu-netduinoplus2/drivers_bench.c, arm-none-eabi-gcc -Os with the firmware's "
        "flags and -Werror) links the real drivers and the board layer (ports/board/ratboard.c) "
        "on an I2C ops table whose leaf is the fake chips of the drivers' unit tests "
        "(firmware/drivers/tests/fake_chips.c), and runs on QEMU's netduinoplus2 with "
        "`-icount shift=0`: TIM2 at 1 GHz counts instructions, as in the HITL "
        "(docs/results/hitl.md). Per tick, armed, 8 servos at 1500 us: ratboard_output (the "
        "PCA9685's MODE1 check and its burst) and ratboard_input (the MPU-6050's INT_STATUS, "
        "FIFO_COUNT, FIFO read of 8-9 frames at 500 Hz and their mean; the feet), "
        f"{ins['setups'][0]['ticks']} ticks per set-up after 5 of warm-up.",
        "",
        "The fake is not counted: TIM2 is also read around every call of a leaf behind the ops "
        "(I2C transfer, delay, GPIO read), and those windows plus the timing wrapper's own "
        "bookkeeping per call (measured against a leaf that returns at once: "
        + ", ".join(f"{k} {v['wrapper_bookkeeping']}" for k, v in cal.items())
        + ' instructions) are subtracted. "drivers" is therefore the tick with a bus leaf '
        "that costs nothing but its return. Checks: a loop of exactly "
        f"{cc['loop_instructions']} instructions measures {cc['measured']}; each set-up runs "
        "a second time with the fake as the bare leaf (no wrapper), and every tick of that "
        "run measures the wrapped tick less exactly the calibrated bookkeeping ("
        + ", ".join(f"{x['bare_run_ticks_off_calibration']}" for x in ins["setups"])
        + " ticks off).",
        "",
        "| feet | drivers: instructions per tick, mean (p50, min, max) | PCA9685 (output) |"
        " IMU + feet (input) | the fake, subtracted | I2C transfers per tick |"
        " us at 168 MHz, 1.1-1.5 CPI | share of the tick (max, 1.5 CPI) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for x in ins["setups"]:
        d = x["drivers_instructions_per_tick"]
        us = d["mean"] / 168.0  # at 1 CPI
        lines.append(
            f"| {x['feet']} | {s(d)} | {x['output_instructions_per_tick']['mean']:.0f} | "
            f"{x['input_instructions_per_tick']['mean']:.0f} | "
            f"{x['fake_instructions_per_tick']['mean']:.0f} | {x['transfers_per_tick']:.0f} | "
            f"{1.1 * us:.0f}-{1.5 * us:.0f} | {100 * x['share_of_tick_at_1_5_cpi']:.2f} % |"
        )
    lines += [
        "",
        "Instructions, not cycles: a 168 MHz Cortex-M4 needs about 1.1-1.5 cycles per "
        "instruction plus flash wait states (QEMU has no cycle model). Left out: the I2C "
        "peripheral's own code, its waits and interrupts (the leaf: what the bus costs is "
        "its time on the wire, the i2c_*_ms fields above) and the ADC's conversion waits; the "
        "fake's conversions finish at once, so each single-shot channel is polled once (a "
        "real ADC can need another poll: the traffic's transfers_per_tick).",
    ]
    return lines


def _ports_markdown(data: dict[str, Any]) -> list[str]:
    lines: list[str] = []
    im = data.get("cortex_m4_images")
    if im:
        a, b = im["ratfw_cm4"], im["ratfw_cm4_drivers"]
        lines += [
            "",
            "## The Cortex-M port with the drivers behind its board hooks",
            "",
            f"ratfw_cm4_drivers.elf (ports/cortex-m/board_drivers.c over ports/board) "
            f"{b['flash_bytes']} bytes of flash and {b['static_ram_bytes']} of static RAM, "
            f"beside ratfw_cm4.elf's {a['flash_bytes']} / {a['static_ram_bytes']} (both host "
            f"links, MinSizeRel): the drivers and the board layer add "
            f"{im['drivers_flash_bytes']} bytes of flash and {im['drivers_static_ram_bytes']} "
            "of RAM (the board's state)."
            + (
                " Instructions per tick on the Cortex-M4F: the next section."
                if data.get("cortex_m4_instructions")
                else " Instructions per tick on the Cortex-M4F: not measured (needs "
                "qemu-system-arm and arm-none-eabi-gcc)."
            ),
        ]
    lines += _instructions_markdown(data.get("cortex_m4_instructions"))
    lines += ["", "## The Linux port's tick jitter (`linux_port`)", ""]
    for j in data.get("linux_port") or []:
        if j is None:
            continue
        w, k = j["wake_late_us"], j["frame_work_us"]
        what = (
            "measured natively (x86-64, this machine, 2 cores shared with other jobs, "
            "SCHED_OTHER: no --rt)"
            if j["real_figure"]
            else "under qemu-aarch64-static: NOT a real figure (user-mode emulation on a "
            "shared x86-64; it says nothing about a Pi)"
        )
        lines.append(
            f"- {j['board']}, {what}: {j['frames']} frames at 60 Hz, timerfd wake-up late by "
            f"p50 {w['p50']:.0f} us, p99 {w['p99']:.0f} us (max {w['max']:.0f}); the frame's "
            f"work (core, drivers over the socket to the models, the twin's tick on the other "
            f"side) p50 {k['p50']:.0f} us, p99 {k['p99']:.0f} us (max {k['max']:.0f})."
        )
    lines += [
        "",
        "## 100-cluster deploys of the deployable plane policy (`deploys`)",
        "",
        "| run | exit | clusters | forward m | late clusters | frames before ARM / after"
        " DISARM | full-off before ARM | full-off after DISARM | pulses while driven us |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for d in data.get("deploys") or []:
        t = d["pulse_trace"]
        lo, hi = t.get("pulse_us_range_while_driven") or (0, 0)
        lines.append(
            f"| {d['run']} | {d['exit_code']} | {d['clusters']} | "
            f"{d['forward_distance_m']:.3f} | {d['late_clusters']} | "
            f"{t.get('frames_before_arm')} / {t.get('frames_after_disarm')} | "
            f"{t.get('full_off_before_arm')} | {t.get('full_off_after_disarm')} | "
            f"{lo:.0f}-{hi:.0f} |"
        )
    lines += [
        "",
        "Commands in each row's `command` (board.json); the pulse trace is the PCA9685"
        " model's output per frame (`--pulse-trace`).",
        "",
    ]
    return lines
