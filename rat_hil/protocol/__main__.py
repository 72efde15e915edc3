"""``python -m rat_hil.protocol``: regenerate the Python dialect module and the host link's
message classes from the XML."""

from rat_hil.protocol import gen_messages
from rat_hil.protocol._generate import FIRMWARE_XML, GENERATED_DIR, PACKAGE_XML, regenerate

regenerate()
gen_messages.write(FIRMWARE_XML)
print(f"regenerated {GENERATED_DIR / 'rat_hil.py'}, {gen_messages.MESSAGES_PY} and {PACKAGE_XML}")
