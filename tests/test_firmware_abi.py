"""The ctypes view of the C structs (rat_hil/native/structs.py) against the compiled headers:
sizes, and each field's name and offset as the C compiler laid them out."""

from __future__ import annotations

import ctypes as ct

import pytest

from rat_hil.native.binding import CAN_RECORD_LEN, LINKS, load
from rat_hil.native.firmware import Firmware
from rat_hil.native.structs import ABI, Counters, ServoCal, abi_mismatches, c_fields
from rat_hil.protocol import RESULT_ACCEPTED, RESULT_INVALID


def test_every_mirror_matches_the_c_layout_field_by_field() -> None:
    lib = load()
    assert abi_mismatches(lib) == []
    for which, mirror in ABI.items():
        c = c_fields(lib, which)
        assert [name for name, _ in c] == [name for name, *_ in mirror._fields_], mirror


def test_a_mirror_with_swapped_fields_of_equal_size_is_caught(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Same size, same field types, two fields swapped: a size check alone would pass."""
    fields = list(ServoCal._fields_)
    fields[2], fields[3] = fields[3], fields[2]  # min_rad <-> max_rad
    swapped = type("ServoCal", (ct.Structure,), {"_fields_": fields})
    assert ct.sizeof(swapped) == ct.sizeof(ServoCal)
    monkeypatch.setitem(ABI, 5, swapped)
    problems = abi_mismatches(load())
    assert len(problems) == 1 and "ServoCal layout differs" in problems[0], problems
    assert "min_rad" in problems[0] and "max_rad" in problems[0]


def test_a_mirror_missing_its_last_field_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    short = type("Counters", (ct.Structure,), {"_fields_": Counters._fields_[:-1]})
    monkeypatch.setitem(ABI, 7, short)
    problems = abi_mismatches(load())
    assert any("bytes in C" in p for p in problems)
    assert any("Counters layout differs" in p and "fields" in p for p in problems), problems


def test_link_choice_matches_the_c_enum() -> None:
    """binding.LINKS are enum ratfw_host_link's values: each is a transport the library
    switches to (the CAN one sends 13-byte records, binding.CAN_RECORD_LEN), any other
    value is refused."""
    lib = load()
    for name, which in LINKS.items():
        fw = Firmware()
        assert lib.ratfw_host_set_link(fw._fw, which) == RESULT_ACCEPTED, name
        fw.step()  # the first frame sends a heartbeat and a status
        sent = fw.tx()
        if name == "can":
            assert sent and len(sent) % CAN_RECORD_LEN == 0
        else:
            assert sent[:1] == b"\xfd"  # a MAVLink 2 frame
    assert lib.ratfw_host_set_link(fw._fw, max(LINKS.values()) + 1) == RESULT_INVALID
