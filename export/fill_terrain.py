"""Record the training scene in the contract of existing ONNX policies, in place.

Policies exported before the contract had its `terrain` field carry the scene only inside the
trainer's `train_config` metadata. This writes it into the contract JSON (and the flat
`terrain` key) and leaves everything else alone: the graph and its weights, the other
metadata entries, the producer. Used once for the shipped policies:

    python -m export.fill_terrain rat_hil/policies/*.onnx
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import onnx

from rat_hil.core.contract import CONTRACT_KEY, SCHEMA_V0, terrain_from_metadata
from rat_hil.training.export import ExportError, load_model


def fill_terrain(path: str | Path, terrain: str | None = None) -> tuple[str, bool]:
    """Set the contract's `terrain` of the ONNX file at `path` (default: from its
    train_config); returns (terrain, whether the file changed)."""
    from mujoco_twin.names import SCENES

    model = load_model(path)
    meta = {p.key: p.value for p in model.metadata_props}
    if CONTRACT_KEY not in meta:
        raise ExportError(f"{path} has no policy contract; re-export it with `rat-hil export`")
    scene = terrain or terrain_from_metadata(meta)
    if not scene:
        raise ExportError(f"{path}: its metadata does not name a training scene; give one")
    if scene not in SCENES:
        raise ExportError(f"{path}: unknown scene {scene!r} (one of {', '.join(SCENES)})")
    updates = {"terrain": scene}
    raw = meta[CONTRACT_KEY]
    if raw.strip() != SCHEMA_V0:  # schema 0 has flat keys only
        contract = json.loads(raw)
        contract["terrain"] = scene
        updates[CONTRACT_KEY] = json.dumps(contract, sort_keys=True)
    if all(meta.get(k) == v for k, v in updates.items()):
        return scene, False
    for entry in model.metadata_props:
        if entry.key in updates:
            entry.value = updates.pop(entry.key)
    for key, value in updates.items():  # keys the file did not have yet
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return scene, True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("policies", nargs="+", type=Path, help="ONNX policy files, changed in place")
    p.add_argument("--terrain", help="the scene (default: the file's train_config says)")
    args = p.parse_args(argv)
    for path in args.policies:
        try:
            scene, changed = fill_terrain(path, args.terrain)
        except ExportError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"{path}: terrain {scene}" + ("" if changed else " (already recorded)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
