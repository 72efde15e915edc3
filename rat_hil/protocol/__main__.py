"""``python -m rat_hil.protocol``: regenerate the Python dialect module and the host link's
message classes from the XML."""

from rat_hil.protocol._generate import GENERATED_DIR, PACKAGE_XML, regenerate
from rat_hil.protocol.gen_messages import MESSAGES_PY

regenerate()
print(f"regenerated {GENERATED_DIR / 'rat_hil.py'}, {MESSAGES_PY} and {PACKAGE_XML}")
