"""Generation of rat_hil/link/messages.py, the host link's logical message classes, from the
dialect XML (firmware/protocol/rat_hil.xml), as firmware/tools/gen_dbc.py makes the DBC.

``python -m rat_hil.protocol`` writes it after the pymavlink module
(rat_hil/protocol/_generate.py); tests/test_link_messages_gen.py regenerates it and fails if
the committed file differs. The rules, so that a new message is one XML edit:

- Which messages: every message of the dialect file itself (not its includes: the standard
  HEARTBEAT) except NOT_HOST_LINK, the simulator buses and the board's diagnostics.
- Class name: the MAVLink name without ``RAT_``, in CamelCase (RAT_EST_LEGS_SET ->
  EstLegsSet), except the names in RENAMES, which predate the rule.
- Fields: the XML's, in its order. uint*/int* -> int, float/double -> float, char[n] -> str,
  other arrays -> tuple of int or float. The class docstring is the message's <description>,
  each field's comment its text (with type, units and enum).
- Defaults: a field after <extensions/> defaults to its zero (0, 0.0, "", a tuple of zeros):
  what MAVLink 2 gives when an older peer does not send it. Any other field has a default only
  with the MAVLink schema's ``default`` attribute (``default="0"``: the field's zero; a number
  or NaN otherwise), and as in any dataclass every field after one with a default needs one.
- EXTRA_FIELDS: logical fields no payload carries (the sender's component id as a flag);
  HIDDEN_FIELDS: fields kept out of repr() (a key).
"""

from __future__ import annotations

import textwrap
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from rat_hil.protocol._generate import FIRMWARE_XML, PACKAGE_DIR

#: The generated module (a source tree's; the package's own copy is the same file).
MESSAGES_PY = PACKAGE_DIR.parent / "link" / "messages.py"
#: Messages of the dialect that are not the host link: the SITL's and the HITL's simulator
#: buses (rat_hil/sim/hitl.py) and the board's diagnostics (rat-hil doctor reads it raw).
NOT_HOST_LINK = frozenset(
    {"RAT_HIL_SENSOR", "RAT_HIL_SERVO", "RAT_HIL_FRAME", "RAT_HIL_CLOCK", "RAT_BOARD_STATUS"}
)
#: Logical names that are not the rule's (they predate the generator; callers import them).
RENAMES = {
    "RAT_CLUSTER_STATE": "ClusterReport",
    "RAT_AUTO_ACTION": "OnboardAction",
    "RAT_STATUSTEXT": "StatusText",
    "RAT_CALIB_GET": "CalibrationGet",
    "RAT_CALIB_SET": "CalibrationSet",
    "RAT_CALIB": "Calibration",
    "RAT_CALIB_IMU_SET": "ImuCalibrationSet",
    "RAT_CALIB_IMU": "ImuCalibration",
    "RAT_CALIB_FEET_SET": "FootCalibrationSet",
    "RAT_CALIB_FEET": "FootCalibration",
}
#: message -> (name, annotation, default, comment) of logical fields outside the payload
EXTRA_FIELDS = {
    "RAT_STATUSTEXT": (
        (
            "from_sitl",
            "bool",
            "False",
            "Sent by the SITL's twin (its scene announcement, component 200), not by the "
            "firmware: the sender's component id, not a payload field.",
        ),
    ),
}
#: (message, field) pairs that repr() leaves out
HIDDEN_FIELDS = frozenset({("RAT_SETUP_SIGNING", "secret_key")})

_INT_TYPES = {
    "uint8_t",
    "int8_t",
    "uint16_t",
    "int16_t",
    "uint32_t",
    "int32_t",
    "uint64_t",
    "int64_t",
}
_FLOAT_TYPES = {"float", "double"}
_WIDTH = 100  # pyproject.toml's line length

_HEADER = '''\
"""The logical messages of the host link: what the host and the firmware tell each other.

One frozen dataclass per message the link carries, named for what it means. A codec
(rat_hil.link.codec.LinkCodec) turns them into bytes and back: MavlinkCodec (the rat_hil
dialect) and CanCodec (its DBC). LinkRobot speaks only these classes; nothing above the codec
sees a MAVLink type string.

GENERATED from firmware/protocol/rat_hil.xml by rat_hil/protocol/gen_messages.py (its rules:
docs/link.md): do not edit; change the XML and run `python -m rat_hil.protocol`
(tests/test_link_messages_gen.py fails while this file differs from a regeneration). Field
names and meanings are the dialect's (docs/protocol.md); arrays are tuples, fixed-size
strings str.

Not here: the simulator buses (RAT_HIL_SENSOR/SERVO/FRAME/CLOCK, rat_hil/sim/hitl.py) and the
board's diagnostics (RAT_BOARD_STATUS), which are not the host link, and the standard MAVLink
HEARTBEAT (for generic ground stations only).
"""

from __future__ import annotations

'''


@dataclass(frozen=True)
class Field:
    """One dataclass field as the generator writes it."""

    name: str
    annotation: str
    default: str | None  # Python source of the default, None: required
    comment: str
    hidden: bool = False


@dataclass(frozen=True)
class Message:
    """One logical message: its class and the dialect message it is."""

    mavlink_name: str
    msg_id: int
    class_name: str
    description: str
    fields: tuple[Field, ...]


def class_name(mavlink_name: str) -> str:
    """The logical class name of a dialect message (RENAMES, else the CamelCase rule)."""
    if mavlink_name in RENAMES:
        return RENAMES[mavlink_name]
    stem = mavlink_name.removeprefix("RAT_")
    return "".join(part.capitalize() for part in stem.split("_") if part)


def _text(elem: ET.Element | None) -> str:
    return " ".join((elem.text or "").split()) if elem is not None else ""


def _zero(base: str, length: int) -> str:
    if base == "char":
        return '""'
    scalar = "0.0" if base in _FLOAT_TYPES else "0"
    return f"({scalar},) * {length}" if length else scalar


def _default(where: str, base: str, length: int, value: str) -> str:
    """Python source of an XML ``default`` attribute for a field of type base[length]."""
    if value == "0":
        return _zero(base, length)
    if base == "char":
        raise ValueError(f'{where}: a char field takes only default="0" (the empty string)')
    if value == "NaN" and base in _FLOAT_TYPES:
        scalar = 'float("nan")'
    else:
        try:  # the schema's forms: decimal, 0x.., 0b.., 2**n
            number = 2 ** int(value[3:]) if value.startswith("2**") else int(value, 0)
        except ValueError:
            number = int(value) if value.isdigit() else None  # a decimal with leading zeros
        if number is None:
            raise ValueError(
                f'{where}: default="{value}" is not a number of its type {base} '
                "(decimal, 0x.., 0b.., 2**n, or NaN for floats)"
            )
        scalar = repr(float(number)) if base in _FLOAT_TYPES else repr(number)
    return f"({scalar},) * {length}" if length else scalar


def _field(msg_name: str, elem: ET.Element, extension: bool) -> Field:
    name, ftype = elem.get("name", ""), elem.get("type", "")
    where = f"{msg_name}.{name}"
    base, _, rest = ftype.partition("[")
    length = int(rest.rstrip("]")) if rest else 0
    if base == "char":
        annotation = "str"
    elif base in _INT_TYPES or base in _FLOAT_TYPES:
        scalar = "float" if base in _FLOAT_TYPES else "int"
        annotation = f"tuple[{scalar}, ...]" if length else scalar
    else:
        raise ValueError(f"{where}: unknown field type {ftype!r}")
    default = elem.get("default")
    if default is not None:
        source: str | None = _default(where, base, length, default)
    else:
        source = _zero(base, length) if extension else None
    tags = [ftype] + [elem.get(a, "") for a in ("units", "enum") if elem.get(a)]
    if extension:
        tags.append("extension")
    comment = f"{_text(elem)} [{', '.join(tags)}]"
    return Field(name, annotation, source, comment, (msg_name, name) in HIDDEN_FIELDS)


def read_messages(xml: Path = FIRMWARE_XML) -> list[Message]:
    """The host link's messages of a dialect file, in the file's order."""
    out: list[Message] = []
    names: dict[str, str] = {}
    for elem in ET.parse(xml).getroot().iter("message"):
        mav = elem.get("name", "")
        if mav in NOT_HOST_LINK:
            continue
        cls = class_name(mav)
        if cls in names:
            raise ValueError(f"{mav} and {names[cls]} both map to the class {cls}: rename one")
        names[cls] = mav
        fields: list[Field] = []
        extension = False
        for child in elem:
            if child.tag == "extensions":
                extension = True
            elif child.tag == "field":
                fields.append(_field(mav, child, extension))
        fields += [Field(*extra) for extra in EXTRA_FIELDS.get(mav, ())]
        for before, after in zip(fields, fields[1:], strict=False):
            if before.default is not None and after.default is None:
                raise ValueError(
                    f"{mav}.{after.name} has no default but follows {before.name}, which has "
                    f'one: give it default="0" in the XML, or move it before {before.name}'
                )
        description = _text(elem.find("description"))
        out.append(Message(mav, int(elem.get("id", "0")), cls, description, tuple(fields)))
    return out


def _docstring(text: str, indent: str) -> list[str]:
    if '"""' in text or "\\" in text:
        raise ValueError(f"a description with a backslash or triple quote: {text[:60]!r}")
    lines = textwrap.wrap('"""' + text, _WIDTH - len(indent) - 3, break_on_hyphens=False)
    lines[-1] += '"""'
    return [indent + line for line in lines]


def _comment(text: str, indent: str) -> list[str]:
    prefix = indent + "#: "
    return textwrap.wrap(
        text, _WIDTH, initial_indent=prefix, subsequent_indent=prefix, break_on_hyphens=False
    )


def _class(msg: Message) -> list[str]:
    doc = f"{msg.mavlink_name} ({msg.msg_id}). {msg.description}"
    lines = ["", "", "@dataclass(frozen=True)", f"class {msg.class_name}:"]
    lines += _docstring(doc, "    ") + [""]
    for f in msg.fields:
        lines += _comment(f.comment, "    ")
        if f.hidden:
            keep = f"default={f.default}, " if f.default is not None else ""
            default = f"field({keep}repr=False)"
            lines.append(f"    {f.name}: {f.annotation} = {default}")
        elif f.default is not None:
            lines.append(f"    {f.name}: {f.annotation} = {f.default}")
        else:
            lines.append(f"    {f.name}: {f.annotation}")
    return lines


def render(xml: Path = FIRMWARE_XML) -> str:
    """The text of rat_hil/link/messages.py for a dialect file."""
    msgs = read_messages(xml)
    hidden = any(f.hidden for m in msgs for f in m.fields)
    imports = "dataclass, field" if hidden else "dataclass"
    lines = [f"{_HEADER}from dataclasses import {imports}"]
    for msg in msgs:
        lines += _class(msg)
    names = [m.class_name for m in msgs]
    lines += ["", "", "#: Every logical message of the host link.", "Message = ("]
    lines += [f"    {'| ' if k else ''}{n}" for k, n in enumerate(names)]
    lines += [")", "MESSAGE_TYPES: tuple[type, ...] = ("]
    lines += [f"    {n}," for n in names]
    lines += [")", "#: logical message class <-> its message of the rat_hil dialect (same fields)"]
    lines += ["MAVLINK_NAMES: dict[type, str] = {"]
    lines += [f'    {m.class_name}: "{m.mavlink_name}",' for m in msgs]
    extra = sorted({e[0] for extras in EXTRA_FIELDS.values() for e in extras})
    lines += ["}", "#: logical fields that no payload carries (EXTRA_FIELDS of the generator)"]
    quoted = ", ".join(f'"{e}"' for e in extra)
    lines += [
        f"NOT_IN_PAYLOAD = frozenset({{{quoted}}})" if extra else "NOT_IN_PAYLOAD = frozenset()"
    ]
    lines.append("")
    return "\n".join(lines)


def write(xml: Path = FIRMWARE_XML, out: Path = MESSAGES_PY) -> Path:
    """Write the generated module (only when its text changes, so mtimes stay put)."""
    text = render(xml)
    if not out.is_file() or out.read_text() != text:
        out.write_text(text)
    return out
