"""rat_hil/link/messages.py is generated from the dialect XML (rat_hil/protocol/gen_messages.py).

The committed module must be byte-identical to a regeneration from firmware/protocol/rat_hil.xml;
a message added to (a copy of) the XML becomes a class with the XML's fields, types, defaults
and description, with nothing else edited; XML the generator cannot express gets one error
that says what to change.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest

from rat_hil.link import messages as lm
from rat_hil.link.codec import MAVLINK_NAMES
from rat_hil.protocol import _generate, gen_messages

#: a message that is no part of the dialect: an extension field, an XML default, an array,
#: a string, a NaN default and a name the CamelCase rule maps
NEW_MESSAGE = """
    <message id="44099" name="RAT_LEG_PROBE">
      <description>Host -> firmware: probe one leg's tendon (a test message).</description>
      <field type="uint8_t" name="leg">Leg 0..3.</field>
      <field type="float[3]" name="tension" units="N">Tendon tension per segment.</field>
      <field type="char[8]" name="label">A label.</field>
      <field type="float" name="limit" default="NaN">Tension limit (NaN: none).</field>
      <field type="uint16_t" name="count" default="0x10">Probes.</field>
      <extensions/>
      <field type="uint32_t[2]" name="window">Extension: the probe window.</field>
    </message>
"""


def _xml_with(tmp_path: Path, block: str) -> Path:
    """A copy of the dialect (and its include) with block inserted before </messages>."""
    text = _generate.FIRMWARE_XML.read_text()
    assert text.count("</messages>") == 1
    xml = tmp_path / "rat_hil.xml"
    xml.write_text(text.replace("</messages>", block + "  </messages>"))
    for name in _generate.INCLUDES:
        (tmp_path / name).write_bytes((_generate.FIRMWARE_XML.parent / name).read_bytes())
    return xml


def _load(path: Path, name: str, monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)  # dataclasses resolve string annotations
    spec.loader.exec_module(module)
    return module


def test_the_committed_classes_are_the_xmls() -> None:
    committed = gen_messages.MESSAGES_PY.read_text()
    assert gen_messages.render(_generate.FIRMWARE_XML) == committed, (
        "rat_hil/link/messages.py is out of date with firmware/protocol/rat_hil.xml "
        "(or was edited by hand): run `python -m rat_hil.protocol`"
    )
    assert Path(lm.__file__).resolve() == gen_messages.MESSAGES_PY
    # the codecs' table is the generated one, one entry per class, in the XML's order
    assert MAVLINK_NAMES is lm.MAVLINK_NAMES
    assert list(MAVLINK_NAMES) == list(lm.MESSAGE_TYPES)


def test_names_defaults_and_docs_follow_the_rules() -> None:
    assert gen_messages.class_name("RAT_EST_LEGS_SET") == "EstLegsSet"
    assert gen_messages.class_name("RAT_CLUSTER_STATE") == "ClusterReport"  # RENAMES
    assert lm.MAVLINK_NAMES[lm.EstLegsSet] == "RAT_EST_LEGS_SET"
    # extensions default to zero, XML default="0" too, the rest are required
    assert lm.Info.__dataclass_fields__["policy_id"].default == ""
    assert lm.Command(command=1) == lm.Command(command=1, param=0)
    assert lm.Heartbeat() == lm.Heartbeat(tick=0, flags=0, node=0, state=0)
    assert lm.Calibration.__dataclass_fields__["result"].default == 0
    with pytest.raises(TypeError, match="missing 1 required positional argument: 'nonce'"):
        lm.Hello(protocol_version=1)  # type: ignore[call-arg]
    # the XML's order (the wire carries fields by size, the classes by declaration)
    assert [f.name for f in dataclasses.fields(lm.CalibrationSet)][-2:] == ["servo", "direction"]
    assert lm.Hello.__doc__ is not None and "start of the handshake" in lm.Hello.__doc__
    # the generator's tables: a field outside the payload, a field kept out of repr()
    assert lm.StatusText(tick=1, severity=6, text="x").from_sitl is False
    assert sorted(lm.NOT_IN_PAYLOAD) == ["from_sitl"]
    assert "secret_key" not in repr(lm.SetupSigning(initial_timestamp=1, secret_key=(7,) * 32))


def test_a_message_added_to_the_xml_appears_as_a_class(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    xml = _xml_with(tmp_path, NEW_MESSAGE)
    out = gen_messages.write(xml, tmp_path / "messages.py")
    mod = _load(out, "_rat_hil_messages_new", monkeypatch)
    probe = mod.LegProbe
    assert probe in mod.MESSAGE_TYPES and mod.MAVLINK_NAMES[probe] == "RAT_LEG_PROBE"
    assert len(mod.MESSAGE_TYPES) == len(lm.MESSAGE_TYPES) + 1
    fields = {f.name: f for f in dataclasses.fields(probe)}
    assert list(fields) == ["leg", "tension", "label", "limit", "count", "window"]
    assert [f.type for f in fields.values()] == [
        "int",
        "tuple[float, ...]",
        "str",
        "float",
        "int",
        "tuple[int, ...]",
    ]
    msg = probe(leg=2, tension=(1.0, 2.0, 3.0), label="fl")
    assert math.isnan(msg.limit) and msg.count == 16 and msg.window == (0, 0)
    assert "probe one leg's tendon" in (probe.__doc__ or "")
    assert "Tendon tension per segment. [float[3], N]" in out.read_text()

    # the classes that were there are unchanged: only the new one's text was added
    def shape(cls: type) -> list[tuple[str, object, object]]:
        return [(f.name, f.type, f.default) for f in dataclasses.fields(cls)]

    assert {c.__name__: shape(c) for c in mod.MESSAGE_TYPES if c is not probe} == {
        c.__name__: shape(c) for c in lm.MESSAGE_TYPES
    }
    # the same XML edit is a valid dialect message for mavgen (the wire side of "one edit")
    dialect = _generate.generate(xml, tmp_path / "dialect")
    assert "MAVLINK_MSG_ID_RAT_LEG_PROBE = 44099" in dialect.read_text()


@pytest.mark.parametrize(
    ("block", "error"),
    [
        (  # a required field after one with a default
            '<message id="44098" name="RAT_BAD"><description>x</description>'
            '<field type="uint8_t" name="a" default="0">a</field>'
            '<field type="uint8_t" name="b">b</field></message>',
            r'RAT_BAD\.b has no default but follows a.*default="0"',
        ),
        (
            '<message id="44098" name="RAT_BAD"><description>x</description>'
            '<field type="char[4]" name="s" default="1">s</field></message>',
            r'RAT_BAD\.s: a char field takes only default="0"',
        ),
        (
            '<message id="44098" name="RAT_BAD"><description>x</description>'
            '<field type="uint8_t" name="n" default="NaN">n</field></message>',
            r'RAT_BAD\.n: default="NaN" is not a number of its type uint8_t',
        ),
        (
            '<message id="44098" name="RAT_BAD"><description>x</description>'
            '<field type="half" name="h">h</field></message>',
            r"RAT_BAD\.h: unknown field type 'half'",
        ),
        (  # the rule's name of a new message is taken by a renamed one
            '<message id="44098" name="RAT_CLUSTER_REPORT"><description>x</description>'
            '<field type="uint8_t" name="a">a</field></message>',
            r"RAT_CLUSTER_REPORT and RAT_CLUSTER_STATE both map to the class ClusterReport",
        ),
    ],
    ids=["default-order", "char-default", "nan-int", "unknown-type", "name-clash"],
)
def test_what_the_generator_cannot_express_is_one_clear_error(
    tmp_path: Path, block: str, error: str
) -> None:
    xml = _xml_with(tmp_path, block)
    out = tmp_path / "messages.py"
    with pytest.raises(ValueError, match=error):
        gen_messages.write(xml, out)
    assert not out.exists()  # nothing half written
