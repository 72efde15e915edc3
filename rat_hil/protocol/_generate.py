"""Generation of the Python MAVLink module from the dialect XML (pymavlink's mavgen).

The committed module rat_hil/protocol/generated/rat_hil.py is the output of
``generate(FIRMWARE_XML, <dir>)``; tests/test_protocol.py regenerates it into a temporary
directory and fails if the committed file differs (drift between XML and module). The host
link's message classes (rat_hil/link/messages.py) are generated from the same XML by
rat_hil/protocol/gen_messages.py (checked by tests/test_link_messages_gen.py). Regenerate both
after editing firmware/protocol/rat_hil.xml with:

    python -m rat_hil.protocol
"""

from __future__ import annotations

import shutil
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
#: The copy of the dialect shipped inside the Python package (package data).
PACKAGE_XML = PACKAGE_DIR / "rat_hil.xml"
#: The single source of truth, next to the firmware (exists in a source tree only).
FIRMWARE_XML = PACKAGE_DIR.parents[1] / "firmware" / "protocol" / "rat_hil.xml"
GENERATED_DIR = PACKAGE_DIR / "generated"
#: XML files the dialect includes (beside it, in firmware/protocol/ and in the package).
INCLUDES = ("minimal.xml",)
MODULE_NAME = "rat_hil.py"
#: Records the pymavlink version that generated the module (output differs across versions).
VERSION_FILE = "pymavlink_version.txt"


def pymavlink_version() -> str:
    from importlib.metadata import version

    return version("pymavlink")


def generate(xml: Path, out_dir: Path) -> Path:
    """Run mavgen (Python 3, MAVLink 2) on xml; returns the path of the generated module."""
    from pymavlink.generator import mavgen

    out_dir.mkdir(parents=True, exist_ok=True)
    # mavgen names the module after the XML file; generate from a copy named rat_hil.xml so
    # that the output does not depend on where the XML lives.
    staging = out_dir / "_xml"
    staging.mkdir(exist_ok=True)
    src = staging / "rat_hil.xml"
    shutil.copyfile(xml, src)
    for name in INCLUDES:  # mavgen resolves includes beside the XML
        shutil.copyfile(xml.parent / name, staging / name)
    out = out_dir / MODULE_NAME
    opts = mavgen.Opts(
        str(out), wire_protocol=mavgen.mavparse.PROTOCOL_2_0, language="Python3", validate=True
    )
    if not mavgen.mavgen(opts, [str(src)]):
        raise RuntimeError(f"mavgen failed on {xml}")
    shutil.rmtree(staging)
    (out_dir / VERSION_FILE).write_text(pymavlink_version() + "\n")
    return out


def regenerate() -> None:
    """Regenerate the committed module and the package copy of the XML from firmware/ (the
    message classes: gen_messages.write, which ``python -m rat_hil.protocol`` runs after this)."""
    if not FIRMWARE_XML.is_file():
        raise FileNotFoundError(f"{FIRMWARE_XML} not found (regenerate from a source tree)")
    generate(FIRMWARE_XML, GENERATED_DIR)
    shutil.copyfile(FIRMWARE_XML, PACKAGE_XML)
    for name in INCLUDES:
        shutil.copyfile(FIRMWARE_XML.parent / name, PACKAGE_DIR / name)
