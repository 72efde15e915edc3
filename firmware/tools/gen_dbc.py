"""Write firmware/protocol/rat_hil.dbc, the CAN link's schema, from the MAVLink dialect.

The DBC is the schema both ends of the CAN link build from (cantools: the firmware's C at
build time, the host's codec at run time); this script only lays it out once from the
dialect, so that the two links carry the same logical messages (docs/can.md). It is not run
by the build: run it after changing firmware/protocol/rat_hil.xml and commit the result
(tests/test_can_schema.py fails while they differ).

    python firmware/tools/gen_dbc.py            # rewrites firmware/protocol/rat_hil.dbc

Layout (docs/can.md): each logical message becomes the DBC messages RAT_<NAME>_<k> on
consecutive 11-bit identifiers; the dialect's fields in declaration order, array elements as
separate signals <field>_<i>, packed greedily, a field never split over two frames;
integers and IEEE floats little-endian.
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parent.parent
XML = FIRMWARE / "protocol" / "rat_hil.xml"
DBC = FIRMWARE / "protocol" / "rat_hil.dbc"

#: (dialect message, DBC name stem, sender, expected rate) per identifier range, in
#: identifier (= priority) order. Host -> firmware: stops and actions first; firmware ->
#: host: cluster state first, telemetry last; SITL truth last of all.
HOST_TO_FW = [
    ("RAT_COMMAND", "RAT_COMMAND", "on demand (disarm: a stop wins arbitration)"),
    ("RAT_ACTION", "RAT_ACTION", "tick_hz / n_step (12 Hz)"),
    ("RAT_HEARTBEAT", "RAT_HOST_HEARTBEAT", "1-10 Hz (feeds the watchdog)"),
    ("RAT_HELLO", "RAT_HELLO", "once per session"),
    ("RAT_CONFIG_SET", "RAT_CONFIG_SET", "once per session"),
    ("RAT_CALIB_GET", "RAT_CALIB_GET", "on demand"),
    ("RAT_CALIB_SET", "RAT_CALIB_SET", "calibration upload"),
    ("RAT_CALIB_IMU_SET", "RAT_CALIB_IMU_SET", "calibration upload"),
    ("RAT_CALIB_FEET_SET", "RAT_CALIB_FEET_SET", "calibration upload"),
    ("RAT_SETUP_SIGNING", "RAT_SETUP_SIGNING", "rat-hil pair"),
    ("RAT_EST_LEGS_SET", "RAT_EST_LEGS_SET", "leg table upload"),
    ("RAT_EST_SERVO_SET", "RAT_EST_SERVO_SET", "servo model upload"),
]
FW_TO_HOST = [
    ("RAT_CLUSTER_STATE", "RAT_CLUSTER_STATE", "tick_hz / n_step (12 Hz)"),
    ("RAT_COMMAND_ACK", "RAT_COMMAND_ACK", "per command"),
    ("RAT_AUTO_ACTION", "RAT_AUTO_ACTION", "12 Hz in autonomous mode"),
    ("RAT_HEARTBEAT", "RAT_HEARTBEAT", "1 Hz"),
    ("RAT_INFO", "RAT_INFO", "per hello"),
    ("RAT_CONFIG", "RAT_CONFIG", "on demand"),
    ("RAT_STATUS", "RAT_STATUS", "1 Hz and on demand"),
    ("RAT_STATUSTEXT", "RAT_STATUSTEXT", "events"),
    ("RAT_CALIB", "RAT_CALIB", "on demand"),
    ("RAT_CALIB_IMU", "RAT_CALIB_IMU", "on demand"),
    ("RAT_CALIB_FEET", "RAT_CALIB_FEET", "on demand"),
    ("RAT_TICK_TELEMETRY", "RAT_TICK_TELEMETRY", "tick_hz (60 Hz) when telemetry is on"),
    ("RAT_EST_LEGS", "RAT_EST_LEGS", "on demand"),
    ("RAT_EST_SERVO", "RAT_EST_SERVO", "on demand"),
]
SITL_TO_HOST = [
    ("RAT_SITL_TRUTH", "RAT_SITL_TRUTH", "12 Hz (SITL only)"),
    ("RAT_STATUSTEXT", "RAT_SITL_STATUSTEXT", "scene announcement (SITL only)"),
]
RANGES = [  # (first id, last id, sender, receiver, messages)
    (0x100, 0x17F, "HOST", "FIRMWARE", HOST_TO_FW),
    (0x200, 0x2FF, "FIRMWARE", "HOST", FW_TO_HOST),
    (0x300, 0x33F, "SITL", "HOST", SITL_TO_HOST),
]
AUTH_ID = 0x17F
AUTH_NAME = "RAT_AUTH"
#: the firmware's MAC of the message before it (issue 26: robot-to-host authentication)
FW_AUTH_ID = 0x2FF
FW_AUTH_NAME = "RAT_FW_AUTH"

#: dialect type -> (bits, signed, IEEE float)
TYPES = {
    "uint8_t": (8, False, False), "int8_t": (8, True, False), "char": (8, False, False),
    "uint16_t": (16, False, False), "int16_t": (16, True, False),
    "uint32_t": (32, False, False), "int32_t": (32, True, False),
    "uint64_t": (64, False, False), "int64_t": (64, True, False),
    "float": (32, True, True), "double": (64, True, True),
}  # fmt: skip


@dataclass(frozen=True)
class Signal:
    name: str
    bits: int
    signed: bool
    is_float: bool
    start: int  # bit, little-endian (Intel)


@dataclass(frozen=True)
class Segment:
    frame_id: int
    name: str
    message: str  # the dialect's
    index: int
    count: int
    sender: str
    receiver: str
    signals: tuple[Signal, ...]
    rate: str

    @property
    def length(self) -> int:
        return max((s.start + s.bits) // 8 for s in self.signals)


def dialect_fields(xml: Path = XML) -> dict[str, list[tuple[str, str, int]]]:
    """Message -> [(field, base type, array length or 0)] in declaration order."""
    out: dict[str, list[tuple[str, str, int]]] = {}
    for msg in ET.parse(xml).getroot().iter("message"):
        fields = []
        for f in msg.iter("field"):
            t = f.get("type", "")
            n = 0
            if "[" in t:
                t, _, rest = t.partition("[")
                n = int(rest.rstrip("]"))
            fields.append((f.get("name", ""), t, n))
        out[msg.get("name", "")] = fields
    return out


def _segments_of(fields: list[tuple[str, str, int]]) -> list[list[Signal]]:
    segs: list[list[Signal]] = [[]]
    used = 0
    for name, t, n in fields:
        bits, signed, is_float = TYPES[t]
        for i in range(max(n, 1)):
            if used + bits > 64:
                segs.append([])
                used = 0
            segs[-1].append(Signal(f"{name}_{i}" if n else name, bits, signed, is_float, used))
            used += bits
    return segs


def layout(xml: Path = XML) -> list[Segment]:
    fields = dialect_fields(xml)
    out: list[Segment] = []
    for first, last, sender, receiver, messages in RANGES:
        fid = first
        for message, stem, rate in messages:
            segs = _segments_of(fields[message])
            for k, sigs in enumerate(segs):
                out.append(Segment(fid, f"{stem}_{k}", message, k, len(segs), sender, receiver,
                                   tuple(sigs), rate))  # fmt: skip
                fid += 1
        if (
            fid - 1 > last
            or (first == 0x100 and fid > AUTH_ID)
            or (first == 0x200 and fid > FW_AUTH_ID)
        ):
            raise ValueError(f"{sender}: identifiers past 0x{last:X}")
    auth = [Signal("counter", 32, False, False, 0), Signal("mac", 32, False, False, 32)]
    out.append(Segment(AUTH_ID, AUTH_NAME, AUTH_NAME, 0, 1, "HOST", "FIRMWARE", tuple(auth),
                       "after every host message while paired"))  # fmt: skip
    out.append(Segment(FW_AUTH_ID, FW_AUTH_NAME, FW_AUTH_NAME, 0, 1, "FIRMWARE", "HOST",
                       tuple(auth), "after every firmware message while paired"))  # fmt: skip
    return out


def _range(s: Signal) -> str:
    if s.is_float:
        return "[0|0]"  # no range: any IEEE value
    if s.signed:
        return f"[{-(1 << (s.bits - 1))}|{(1 << (s.bits - 1)) - 1}]"
    return f"[0|{(1 << s.bits) - 1}]"


def render(segments: list[Segment]) -> str:
    lines = [
        'VERSION "rat_hil 1"',
        "",
        "NS_ :",
        "\tCM_",
        "\tBA_DEF_",
        "\tBA_",
        "\tBA_DEF_DEF_",
        "\tSIG_VALTYPE_",
        "",
        "BS_:",
        "",
        "BU_: HOST FIRMWARE SITL",
        "",
    ]
    for seg in segments:
        lines.append(f"BO_ {seg.frame_id} {seg.name}: {seg.length} {seg.sender}")
        for s in seg.signals:
            sign = "-" if s.signed else "+"
            lines.append(f' SG_ {s.name} : {s.start}|{s.bits}@1{sign} (1,0) {_range(s)} ""'
                         f" {seg.receiver}")  # fmt: skip
        lines.append("")
    lines.append('CM_ "rat_hil CAN link (docs/can.md); written by firmware/tools/gen_dbc.py '
                 'from firmware/protocol/rat_hil.xml";')  # fmt: skip
    for seg in segments:
        what = ("SecOC-style freshness counter and truncated SHA-256 MAC of the host message "
                "before it" if seg.name == AUTH_NAME
                else "the newest host RAT_AUTH counter the firmware accepted and the truncated "
                "SHA-256 MAC of the firmware message before it" if seg.name == FW_AUTH_NAME
                else f"{seg.message} segment {seg.index} of {seg.count}")  # fmt: skip
        lines.append(f'CM_ BO_ {seg.frame_id} "{what}; {seg.rate}";')
    lines += [
        'BA_DEF_ BO_ "RatMessage" STRING ;',
        'BA_DEF_ BO_ "RatSegment" INT 0 63;',
        'BA_DEF_ BO_ "RatSegments" INT 1 64;',
        'BA_DEF_DEF_ "RatMessage" "";',
        'BA_DEF_DEF_ "RatSegment" 0;',
        'BA_DEF_DEF_ "RatSegments" 1;',
    ]
    for seg in segments:
        lines.append(f'BA_ "RatMessage" BO_ {seg.frame_id} "{seg.message}";')
        lines.append(f'BA_ "RatSegment" BO_ {seg.frame_id} {seg.index};')
        lines.append(f'BA_ "RatSegments" BO_ {seg.frame_id} {seg.count};')
    for seg in segments:
        for s in seg.signals:
            if s.is_float:
                lines.append(f"SIG_VALTYPE_ {seg.frame_id} {s.name} : {1 if s.bits == 32 else 2};")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    out = Path(argv[1]) if len(argv) > 1 else DBC
    out.write_text(render(layout()))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
