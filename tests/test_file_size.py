"""Files about one topic (issue 27 item 2): no hand-written Python file over 600 lines.

Generated files are left out: rat_hil/protocol/generated (pymavlink's dialect module) and
rat_hil/link/messages.py (rat_hil/protocol/gen_messages.py writes it from the XML).
"""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MAX_LINES = 600
FOLDERS = ("rat_hil", "calibration", "export", "mujoco_twin", "tests")
GENERATED = ("rat_hil/protocol/generated/", "rat_hil/link/messages.py")


def too_long(root: Path = REPO) -> list[str]:
    out = []
    for folder in FOLDERS:
        for path in sorted((root / folder).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            if rel.startswith(GENERATED) or "/build/" in rel:
                continue
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > MAX_LINES:
                out.append(f"{rel}: {n} lines")
    return out


def test_no_hand_written_python_file_is_over_600_lines() -> None:
    assert too_long() == [], "split by topic:\n" + "\n".join(too_long())


def test_the_size_rule_sees_a_long_file(tmp_path: Path) -> None:
    (tmp_path / "rat_hil").mkdir()
    (tmp_path / "rat_hil" / "long.py").write_text("x = 1\n" * (MAX_LINES + 1))
    (tmp_path / "rat_hil" / "short.py").write_text("x = 1\n" * MAX_LINES)
    assert too_long(tmp_path) == [f"rat_hil/long.py: {MAX_LINES + 1} lines"]
