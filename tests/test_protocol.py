"""The rat_hil MAVLink dialect: XML <-> generated Python module, and C <-> Python on the wire.

- the committed Python module equals what mavgen makes from firmware/protocol/rat_hil.xml
  (no drift), and the package copy of the XML equals the firmware's;
- message ids sit in a private block that no dialect shipped with pymavlink uses;
- golden vectors (tests/vectors/, made by firmware/tools/ratfw_vectors with the C encoder):
  the committed files equal the tool's output; pymavlink encodes the same fields to the same
  bytes; pymavlink decodes the C bytes to the same fields; the C decoder decodes pymavlink's
  bytes to the same fields;
- a scripted firmware session (tests/vectors/session.json) decodes with pymavlink, its
  cluster state equals the Python time-cluster reference bit for bit, and replaying it through
  the ctypes binding gives the same bytes.
"""

from __future__ import annotations

import json
import math
import re
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from rat_hil import protocol
from rat_hil.core.cluster import TimeCluster
from rat_hil.native.build import cmake_build
from rat_hil.native.firmware import Firmware
from rat_hil.protocol import PROTOCOL_VERSION, _generate, dialect

REPO = Path(__file__).resolve().parents[1]
VECTORS = REPO / "tests" / "vectors"
BUILD_DIR = REPO / "firmware" / "build" / "pytest-release"


@pytest.fixture(scope="module")
def vectors_tool() -> Path:
    cmake_build(BUILD_DIR, build_type="Release", tests=False, targets=("ratfw_vectors",))
    return BUILD_DIR / "tools" / "ratfw_vectors"


def _messages() -> list[dict]:
    return json.loads((VECTORS / "messages.json").read_text())["vectors"]


def _session() -> list[dict]:
    return json.loads((VECTORS / "session.json").read_text())["steps"]


def _f32_bits(x: float) -> int:
    return struct.unpack("<I", struct.pack("<f", x))[0]


def _f64_bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def _same(expected, got, ftype: str = "float") -> bool:
    """Field equality: floats as float32 (doubles as float64) bit patterns (NaN == NaN),
    strings, ints, lists."""
    if isinstance(expected, list):
        return len(expected) == len(got) and all(
            _same(e, g, ftype) for e, g in zip(expected, got, strict=True)
        )
    if ftype == "double":
        return _f64_bits(float(expected)) == _f64_bits(float(got)) or (
            math.isnan(float(expected)) and math.isnan(float(got))
        )
    if isinstance(expected, float) or isinstance(got, float):
        return _f32_bits(float(expected)) == _f32_bits(float(got)) or (
            math.isnan(float(expected)) and math.isnan(float(got))
        )
    return expected == got


def _message_class(name: str):
    return getattr(dialect, f"MAVLink_{name.lower()}_message")


def _ftype(name: str, field: str) -> str:
    cls = _message_class(name)
    return cls.fieldtypes[cls.fieldnames.index(field)]


def _pymavlink_encode(vec: dict) -> bytes:
    cls = _message_class(vec["name"])
    fields = {}
    for field, value in vec["fields"].items():
        fmt = cls.fieldtypes[cls.fieldnames.index(field)]
        fields[field] = value.encode("ascii") if fmt == "char" else value
    msg = cls(**fields)
    mav = dialect.MAVLink(None, vec["sysid"], vec["compid"])
    mav.seq = vec["seq"]
    return msg.pack(mav)


def _pymavlink_decode(frame: bytes):
    mav = dialect.MAVLink(None)
    msgs = mav.parse_buffer(frame) or []
    assert len(msgs) == 1, f"expected one frame, got {msgs}"
    return msgs[0]


# ---- XML and generated module --------------------------------------------------------------
def _definitions(module) -> dict:
    """What the wire format depends on: per message id, name, CRC_EXTRA and field layout;
    plus every enum value."""
    msgs = {
        mid: (
            cls.msgname,
            cls.crc_extra,
            tuple(cls.fieldnames),
            tuple(cls.fieldtypes),
            tuple(cls.array_lengths),
            tuple(cls.ordered_fieldnames),
        )
        for mid, cls in module.mavlink_map.items()
    }
    enums = {
        name: {int(k): e.name for k, e in entries.items()} for name, entries in module.enums.items()
    }
    return {"messages": msgs, "enums": enums}


def _load_module(path: Path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("_rat_hil_regenerated", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_python_module_matches_xml(tmp_path: Path) -> None:
    out = _generate.generate(_generate.FIRMWARE_XML, tmp_path)
    hint = (
        "rat_hil/protocol/generated/rat_hil.py is out of date with firmware/protocol/"
        "rat_hil.xml: run `python -m rat_hil.protocol`"
    )
    # the definitions always agree (independent of the pymavlink version) ...
    assert _definitions(_load_module(out)) == _definitions(dialect), hint
    # ... and with the pymavlink that generated the committed module, so does the text
    committed_version = (_generate.GENERATED_DIR / _generate.VERSION_FILE).read_text().strip()
    if committed_version == _generate.pymavlink_version():
        committed = _generate.GENERATED_DIR / _generate.MODULE_NAME
        assert out.read_text() == committed.read_text(), hint


def test_package_xml_equals_firmware_xml() -> None:
    assert protocol.XML_PATH.read_bytes() == _generate.FIRMWARE_XML.read_bytes(), (
        "rat_hil/protocol/rat_hil.xml differs from firmware/protocol/rat_hil.xml: "
        "run `python -m rat_hil.protocol`"
    )
    for name in _generate.INCLUDES:  # the included standard set, unmodified, in both places
        assert (protocol.XML_PATH.parent / name).read_bytes() == (
            _generate.FIRMWARE_XML.parent / name
        ).read_bytes(), f"run `python -m rat_hil.protocol` ({name})"


def test_message_ids_private_and_unique() -> None:
    import pymavlink

    ids = {name: i for name, i in protocol.MESSAGE_IDS.items() if name.startswith("RAT_")}
    assert len(ids) == 31 and len(set(ids.values())) == 31
    assert all(44000 <= i <= 44099 for i in ids.values())
    # the one standard message, from the included minimal.xml: generic tools see the robot
    assert set(protocol.MESSAGE_IDS) - set(ids) == {"HEARTBEAT"}
    assert protocol.MESSAGE_IDS["HEARTBEAT"] == 0
    shipped = Path(pymavlink.__file__).parent / "dialects" / "v20"
    taken: set[int] = set()
    for xml in shipped.glob("*.xml"):
        taken |= {int(m) for m in re.findall(r'<message id="(\d+)"', xml.read_text())}
    assert taken, "pymavlink ships no dialect XML to compare with"
    assert not taken & set(ids.values())
    assert set(protocol.HOST_TO_FIRMWARE) | set(protocol.FIRMWARE_TO_HOST) == set(
        protocol.MESSAGE_IDS
    )


def test_docs_message_table_matches_the_dialect() -> None:
    """docs/protocol.md section 3 lists every message with its id and maximum payload size."""
    size = {
        "uint8_t": 1,
        "int8_t": 1,
        "char": 1,
        "uint16_t": 2,
        "int16_t": 2,
        "uint32_t": 4,
        "int32_t": 4,
        "float": 4,
        "double": 8,
        "uint64_t": 8,
        "int64_t": 8,
    }
    text = (REPO / "docs" / "protocol.md").read_text()
    rows = re.findall(r"^\| (\d{1,5}) \| ((?:RAT_)?[A-Z_]+) \| [^|]+ \| (\d+) \|", text, re.M)
    documented = {name: (int(mid), int(n)) for mid, name, n in rows}
    actual = {}
    for mid, cls in dialect.mavlink_map.items():
        n = sum(size[t] * (a or 1) for t, a in zip(cls.fieldtypes, cls.array_lengths, strict=True))
        actual[cls.msgname] = (mid, n)
    assert documented == actual, "docs/protocol.md section 3 table is out of date"


def test_protocol_constants() -> None:
    assert protocol.PROTOCOL_VERSION == dialect.RAT_PROTOCOL_VERSION == 1
    assert PROTOCOL_VERSION == protocol.PROTOCOL_VERSION
    # flag bits shared with the Python reference filter
    from rat_hil.core import cluster

    assert cluster.FLAG_LATE_ACTION == dialect.RAT_FLAG_LATE
    assert cluster.FLAG_WATCHDOG == dialect.RAT_FLAG_WATCHDOG
    assert cluster.FLAG_FAULT == dialect.RAT_FLAG_FAULT
    assert cluster.FLAG_NAN_ACTION == dialect.RAT_FLAG_ACTION_REJECTED


# ---- golden vectors ------------------------------------------------------------------------
def test_committed_vectors_equal_c_tool_output(vectors_tool: Path) -> None:
    for mode, name in (("messages", "messages.json"), ("session", "session.json")):
        out = subprocess.run([str(vectors_tool), mode], capture_output=True, text=True, check=True)
        assert out.stdout == (VECTORS / name).read_text(), (
            f"tests/vectors/{name} is stale: regenerate with "
            f"firmware/build/<preset>/tools/ratfw_vectors {mode} > tests/vectors/{name}"
        )


def test_vectors_cover_every_message() -> None:
    vecs = _messages()
    assert {v["name"] for v in vecs} == set(protocol.MESSAGE_IDS)
    assert {v["variant"] for v in vecs} == {"pattern", "zero_tail", "extremes"}


@pytest.mark.parametrize("vec", _messages(), ids=lambda v: f"{v['name']}-{v['variant']}")
def test_pymavlink_encoding_equals_c(vec: dict) -> None:
    assert _pymavlink_encode(vec).hex() == vec["hex"]


@pytest.mark.parametrize("vec", _messages(), ids=lambda v: f"{v['name']}-{v['variant']}")
def test_pymavlink_decodes_c_frame(vec: dict) -> None:
    msg = _pymavlink_decode(bytes.fromhex(vec["hex"]))
    assert msg.get_type() == vec["name"]
    assert msg.get_header().seq == vec["seq"]
    assert msg.get_srcSystem() == vec["sysid"] and msg.get_srcComponent() == vec["compid"]
    for field, expected in vec["fields"].items():
        got = getattr(msg, field)
        assert _same(expected, got, _ftype(vec["name"], field)), f"{field}: {expected!r} != {got!r}"


def test_c_decodes_pymavlink_frames(vectors_tool: Path) -> None:
    vecs = _messages()
    frames = "\n".join(_pymavlink_encode(v).hex() for v in vecs) + "\n"
    out = subprocess.run(
        [str(vectors_tool), "decode"], input=frames, capture_output=True, text=True, check=True
    )
    lines = [json.loads(line) for line in out.stdout.splitlines()]
    assert len(lines) == len(vecs)
    for vec, dec in zip(vecs, lines, strict=True):
        assert dec["ok"], (vec["name"], dec)
        assert dec["reencoded_equal"], vec["name"]
        assert (dec["name"], dec["seq"], dec["sysid"]) == (vec["name"], vec["seq"], vec["sysid"])
        for field, expected in vec["fields"].items():
            ftype = _ftype(vec["name"], field)
            assert _same(expected, dec["fields"][field], ftype), (vec["name"], field)


def test_c_decoder_rejects_corrupted_frames(vectors_tool: Path) -> None:
    frame = bytearray(bytes.fromhex(_messages()[0]["hex"]))
    frame[-3] ^= 0x01
    out = subprocess.run(
        [str(vectors_tool), "decode"],
        input=frame.hex() + "\n",
        capture_output=True,
        text=True,
        check=True,
    )
    assert json.loads(out.stdout)["ok"] is False


# ---- the scripted session -------------------------------------------------------------------
def _frames(hexstr: str) -> list:
    mav = dialect.MAVLink(None)
    msgs = mav.parse_buffer(bytes.fromhex(hexstr)) or []
    assert all(m.get_type() != "BAD_DATA" for m in msgs)
    return msgs


def test_session_decodes_and_matches_python_reference() -> None:
    steps = _session()
    out = [m for s in steps for m in _frames(s["out"])]
    types = [m.get_type() for m in out]
    info = next(m for m in out if m.get_type() == "RAT_INFO")
    assert info.nonce == 0x12345678 and info.protocol_version == protocol.PROTOCOL_VERSION
    assert info.calibration_hash == protocol.calibration_hash(
        [protocol.DEFAULT_SERVO_CALIBRATION] * 8
    )
    config = next(m for m in out if m.get_type() == "RAT_CONFIG")
    assert (config.n_step, config.lockstep, config.telemetry, config.hil) == (3, 1, 1, 1)
    acks = [m for m in out if m.get_type() == "RAT_COMMAND_ACK"]
    assert acks[1].command == dialect.RAT_CMD_ARM and acks[1].result == dialect.RAT_RESULT_ACCEPTED
    # host frames round-trip through pymavlink byte for byte
    for s in steps:
        if s["kind"] == "host":
            msg = _frames(s["in"])[0]
            mav = dialect.MAVLink(None, msg.get_srcSystem(), msg.get_srcComponent())
            mav.seq = msg.get_seq()
            assert msg.pack(mav).hex() == s["in"]
    # lockstep: the first tick waits; cluster 1 = ticks 1..3, then a wait, cluster 2 = 5..7
    ticks = [s for s in steps if s["kind"] == "tick"]
    assert [t["result"] for t in ticks] == [3, 1, 1, 2, 3, 1, 1, 2, 0]
    states = [m for m in out if m.get_type() == "RAT_CLUSTER_STATE"]
    assert [m.cluster_id for m in states] == [1, 2]
    for state, samples in zip(states, (ticks[1:4], ticks[5:8]), strict=True):
        ref = TimeCluster("mean")
        for t in samples:
            s = t["sample"]
            contact = np.array([(s["contacts"] >> k) & 1 for k in range(4)], bool)
            reading = type("R", (), {})()
            reading.vel, reading.gyro = np.array(s["vel"]), np.array(s["gyro"])
            reading.quat, reading.contact = np.array(s["quat"]), contact
            ref.add(reading)
        expected = ref.close(state.cluster_id)
        for name in ("vel", "gyro", "quat"):
            assert np.array_equal(
                np.asarray(getattr(state, name), np.float32), getattr(expected, name)
            ), name
        assert state.contacts == expected.contact_bits
        assert state.n_ticks == 3
    assert states[0].n_air == 0  # ticks 1..3 include tick 3 with contacts
    # HIL servo pulses of cluster 1: a = 0.5 -> 1900 us; 1.5 is clamped to 1, and the
    # firmware's own change limit (0.2 per tick, 0.6 per cluster of 3 from neutral) takes
    # +-1 to +-0.6 -> 1980 / 1020 us
    hil = [m for m in out if m.get_type() == "RAT_HIL_SERVO"]
    assert list(hil[0].servo_us) == [1900, 1100, 1700, 1300, 1980, 1020, 1500, 1980]
    assert states[0].flags & dialect.RAT_FLAG_ACTION_CLAMPED
    assert states[0].flags & dialect.RAT_FLAG_RATE_LIMITED
    assert "RAT_CALIB" in types and "RAT_STATUS" in types and "RAT_STATUSTEXT" in types
    assert (
        acks[-1].command == dialect.RAT_CMD_DISARM and acks[-1].state == dialect.RAT_STATE_DISARMED
    )


def test_session_replays_through_ctypes() -> None:
    fw = Firmware()
    for s in _session():
        if s["kind"] == "host":
            fw.rx(bytes.fromhex(s["in"]))
        else:
            result, _ = fw.step(s["sample"])
            assert result == s["result"]
        assert fw.tx().hex() == s["out"]
