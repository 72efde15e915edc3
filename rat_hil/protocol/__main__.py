"""``python -m rat_hil.protocol``: regenerate the Python dialect module from the XML."""

from rat_hil.protocol._generate import GENERATED_DIR, PACKAGE_XML, regenerate

regenerate()
print(f"regenerated {GENERATED_DIR / 'rat_hil.py'} and {PACKAGE_XML}")
