"""The CAN link's schema (firmware/protocol/rat_hil.dbc, docs/can.md) against the dialect.

cantools loads it; every frame fits classic CAN; the identifiers of a logical message are
consecutive and in its sender's range; and the DBC carries every field of every host-link
message of the MAVLink dialect (name, type, array length), so the two links carry the same
logical messages.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from collections import defaultdict
from pathlib import Path
from types import ModuleType

import cantools
import pytest

from rat_hil.link.codec import load_dialect

ROOT = Path(__file__).resolve().parent.parent
DBC = ROOT / "firmware" / "protocol" / "rat_hil.dbc"
#: sender -> its identifier range (docs/can.md)
RANGES = {"HOST": (0x100, 0x17F), "FIRMWARE": (0x200, 0x2FF), "SITL": (0x300, 0x33F)}
#: the HITL simulator bus is not the host link (docs/protocol.md section 14)
NOT_ON_CAN = {
    "RAT_HIL_SENSOR",
    "RAT_HIL_SERVO",
    "RAT_HIL_FRAME",
    "RAT_HIL_CLOCK",
    "RAT_BOARD_STATUS",
}  # a port's diagnostics (rat-hil doctor): MAVLink only
#: dialect base type -> (bits, signed, IEEE float)
TYPES = {
    "uint8_t": (8, False, False),
    "int8_t": (8, True, False),
    "char": (8, False, False),
    "uint16_t": (16, False, False),
    "int16_t": (16, True, False),
    "uint32_t": (32, False, False),
    "int32_t": (32, True, False),
    "uint64_t": (64, False, False),
    "int64_t": (64, True, False),
    "float": (32, True, True),
    "double": (64, True, True),
}


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return cantools.database.load_file(str(DBC))


def _attr(msg: cantools.database.can.Message, name: str) -> object:
    return msg.dbc.attributes[name].value


def _by_logical(db: cantools.database.can.Database) -> dict[tuple[str, str], list]:
    """(dialect message, sender) -> its DBC messages in segment order."""
    out: dict[tuple[str, str], list] = defaultdict(list)
    for m in db.messages:
        if m.name not in ("RAT_AUTH", "RAT_FW_AUTH"):
            out[(str(_attr(m, "RatMessage")), m.senders[0])].append(m)
    for segs in out.values():
        segs.sort(key=lambda m: int(_attr(m, "RatSegment")))
    return out


def test_frames_fit_classic_can(db: cantools.database.can.Database) -> None:
    assert db.messages, "empty DBC"
    for m in db.messages:
        assert not m.is_extended_frame and m.frame_id <= 0x7FF, m.name
        assert 1 <= m.length <= 8, m.name
        assert len(m.senders) == 1 and m.senders[0] in RANGES, m.name
        end = max(s.start + s.length for s in m.signals)
        assert end <= 8 * m.length, m.name
        for s in m.signals:
            assert s.byte_order == "little_endian", (m.name, s.name)
            # whole fields: a signal starts on a byte and is 1, 2, 4 or 8 bytes
            assert s.start % 8 == 0 and s.length in (8, 16, 32, 64), (m.name, s.name)


def test_ids_in_range_and_consecutive(db: cantools.database.can.Database) -> None:
    ids = [m.frame_id for m in db.messages]
    assert len(ids) == len(set(ids))
    for (name, sender), segs in _by_logical(db).items():
        lo, hi = RANGES[sender]
        first = segs[0].frame_id
        assert [m.frame_id for m in segs] == list(range(first, first + len(segs))), name
        assert all(lo <= m.frame_id <= hi for m in segs), name
        assert [int(_attr(m, "RatSegment")) for m in segs] == list(range(len(segs))), name
        assert all(int(_attr(m, "RatSegments")) == len(segs) for m in segs), name
        stem = re.sub(r"_\d+$", "", segs[0].name)
        assert [m.name for m in segs] == [f"{stem}_{k}" for k in range(len(segs))], name
        if sender == "HOST":
            assert all(m.frame_id < 0x17F for m in segs), name
    auth = db.get_message_by_name("RAT_AUTH")
    assert auth.frame_id == 0x17F and auth.senders == ["HOST"] and auth.length == 8
    assert [(s.name, s.start, s.length, s.is_signed) for s in auth.signals] == [
        ("counter", 0, 32, False),
        ("mac", 32, 32, False),
    ]
    fw_auth = db.get_message_by_name("RAT_FW_AUTH")  # the firmware's (issue 26): its last id
    assert fw_auth.frame_id == 0x2FF and fw_auth.senders == ["FIRMWARE"] and fw_auth.length == 8
    assert [(s.name, s.start, s.length) for s in fw_auth.signals] == [
        ("counter", 0, 32),
        ("mac", 32, 32),
    ]
    # priorities: a stop or action before everything else of the host, the cluster state
    # before everything else of the firmware
    host = sorted((m for m in db.messages if m.senders == ["HOST"]), key=lambda m: m.frame_id)
    fw = sorted((m for m in db.messages if m.senders == ["FIRMWARE"]), key=lambda m: m.frame_id)
    assert _attr(host[0], "RatMessage") == "RAT_COMMAND"
    assert _attr(fw[0], "RatMessage") == "RAT_CLUSTER_STATE"


def _dialect_fields(dialect: ModuleType) -> dict[str, list[tuple[str, str, int]]]:
    out = {}
    for name in dir(dialect):
        cls = getattr(dialect, name)
        if name.startswith("MAVLink_rat_") and name.endswith("_message"):
            lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
            out[cls.msgname] = [
                (f, t, lengths[f]) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)
            ]
    return out


def test_dbc_carries_the_dialect(db: cantools.database.can.Database) -> None:
    """Every host-link message of the dialect, field for field (name, type, array length),
    and nothing else; the SITL's and the host's copies too."""
    dialect = _dialect_fields(load_dialect())
    logical = _by_logical(db)
    carried = {name for name, _ in logical}
    assert carried == set(dialect) - NOT_ON_CAN
    # each direction a message travels in on the serial link has its own identifiers
    assert {s for n, s in logical if n == "RAT_HEARTBEAT"} == {"HOST", "FIRMWARE"}
    assert {s for n, s in logical if n == "RAT_STATUSTEXT"} == {"FIRMWARE", "SITL"}
    assert {s for n, s in logical if n == "RAT_SITL_TRUTH"} == {"SITL"}
    for (name, sender), segs in logical.items():
        signals = [s for m in segs for s in m.signals]
        by_name = {s.name: s for s in signals}
        assert len(by_name) == len(signals), (name, "duplicate signal")
        expected = []
        for field, ftype, n in dialect[name]:
            expected += [f"{field}_{i}" for i in range(n)] if n else [field]
            bits, signed, is_float = TYPES[ftype]
            for sig in [f"{field}_{i}" for i in range(n)] if n else [field]:
                s = by_name.get(sig)
                assert s is not None, (name, sender, sig)
                assert (s.length, s.is_signed, s.is_float) == (bits, signed, is_float), (
                    name,
                    sig,
                    ftype,
                )
                assert (s.scale, s.offset) == (1, 0), (name, sig)
        assert [s.name for s in signals] == expected, (name, sender)


def test_dbc_is_what_the_generator_writes(monkeypatch: pytest.MonkeyPatch) -> None:
    """The committed DBC is firmware/tools/gen_dbc.py's layout of the committed dialect."""
    spec = importlib.util.spec_from_file_location(
        "gen_dbc", ROOT / "firmware" / "tools" / "gen_dbc.py"
    )
    assert spec is not None and spec.loader is not None
    gen = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "gen_dbc", gen)  # dataclasses look their module up
    spec.loader.exec_module(gen)
    assert DBC.read_text() == gen.render(gen.layout()), (
        "firmware/protocol/rat_hil.dbc is stale: run python firmware/tools/gen_dbc.py"
    )


def test_float_signals_round_trip_bit_exact(db: cantools.database.can.Database) -> None:
    """IEEE float signals (SIG_VALTYPE_) carry a float32 unchanged, as the MAVLink link does."""
    import struct

    m = db.get_message_by_name("RAT_ACTION_1")
    v = struct.unpack("<f", struct.pack("<f", 0.1))[0]
    data = m.encode({"action_1": v, "action_2": -1.5})
    assert data[:4] == struct.pack("<f", 0.1)
    assert m.decode(data)["action_1"] == v
