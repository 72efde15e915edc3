"""torch checkpoint (or ONNX file) -> ONNX policy with its full contract.

The graph itself is built by rat_hil/training/to_onnx.py (the training side: input "state"
(batch, 23) float32 raw state, normalisation baked in, output "action" (batch, 8), opset 17,
dynamic batch). This module wraps it: it adds the policy contract (rat_hil.core.contract) to the
metadata, checks the graph's interface (names, shapes, dtype, opset) and runs onnx.checker.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import onnx

from rat_hil.core.contract import (
    SCHEMA,
    SCHEMA_HISTORY,
    PolicyContract,
    default_obs_sources,
    reward_constants,
    terrain_from_metadata,
)
from rat_hil.core.extras import install_command
from rat_hil.core.history import history_spec
from rat_hil.policy.onnx_interface import (
    OPSET,
    ExportError,
    attach_contract,
    check_interface,
)
from rat_hil.policy.runtime import PolicyLoadError


def _load_evaluation(path: Path | None) -> dict[str, Any] | None:
    if path is None or not path.is_file():
        return None
    d = json.loads(path.read_text())
    d.pop("episodes", None)  # the per-episode list does not belong in a model file
    return d


def load_model(path: str | Path) -> onnx.ModelProto:
    """onnx.load, failing like `rat-hil run`/`deploy` do on a file that is not ONNX."""
    try:
        return onnx.load(str(path))
    except Exception as exc:  # noqa: BLE001 - protobuf DecodeError, OSError, ...
        raise ExportError(f"{path}: not a loadable ONNX model ({exc})") from exc


def load_checkpoint(checkpoint: str | Path) -> dict[str, Any]:
    """A `rat-hil train` checkpoint (torch), or ExportError saying why it is not one."""
    try:
        import torch
    except ImportError as exc:
        raise ExportError(
            f"exporting a checkpoint needs torch ({exc}), the [train] extra: "
            f"{install_command('train')}"
        ) from exc
    try:
        d = torch.load(checkpoint, weights_only=False)
        if not isinstance(d, dict) or not {"config", "model", "rms"} <= set(d):
            raise ValueError("no config/model/rms entries")
    except Exception as exc:  # noqa: BLE001 - unpickling raises many unrelated types
        raise ExportError(
            f"{checkpoint}: not a readable `rat-hil train` checkpoint ({exc})"
        ) from exc
    return d


def export_checkpoint(
    checkpoint: str | Path,
    out: str | Path,
    *,
    evaluation: str | Path | None = None,
    default_evaluation: bool = True,
) -> PolicyContract:
    """Export a rat_hil.training checkpoint to `out` with its contract; returns the contract.

    The evaluation result is read from `evaluation` or, if `default_evaluation`, from
    evaluation.json next to the checkpoint (what `rat-hil train --eval-episodes` writes).
    """
    checkpoint, out = Path(checkpoint), Path(out)
    d = load_checkpoint(checkpoint)  # first: it explains a missing torch or a bad file
    from rat_hil.training import to_onnx

    if d["config"].get("method") == "teacher":
        raise ExportError(
            f"{checkpoint} is a privileged teacher: it observes the twin's "
            "truth, which no robot has, and is never exported; distil a "
            "student from it (rat-hil train --method student)"
        )

    to_onnx.export_checkpoint(checkpoint, out)  # the graph and the minimal metadata
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.normalizer import RunningMeanStd

    cfg = TrainConfig.from_dict(d["config"])
    rms = RunningMeanStd((cfg.n_obs,))
    rms.load_state_dict(d["rms"])
    eval_path: Path | None = Path(evaluation) if evaluation else None
    if eval_path is None and default_evaluation:
        eval_path = checkpoint.parent / "evaluation.json"
    model = onnx.load(str(out))
    old = {p.key: p.value for p in model.metadata_props}
    contract = PolicyContract(
        obs_layout=_layout(),
        n_step=cfg.n_step,
        obs_mode=cfg.obs_mode,
        tick_hz=float(cfg.tick_hz),
        obs_sources=default_obs_sources(cfg.obs_mode),
        obs_normalisation="baked_in",
        obs_mean=tuple(float(v) for v in rms.mean),
        obs_std=tuple(float(v) for v in rms.std),
        obs_clip=float(cfg.obs_clip),
        reward=reward_constants(),
        terrain=str(cfg.terrain),
        training_command=str(d.get("command", "")),
        code_revision=old.get("code_revision", to_onnx.code_revision()),
        seed=int(cfg.seed),
        evaluation=_load_evaluation(eval_path),
        opset=OPSET,
        history=history_spec(cfg.history),
        schema=SCHEMA_HISTORY if cfg.history else SCHEMA,
    )
    attach_contract(model, contract)
    onnx.save(model, str(out))
    return contract


def export_onnx(
    src: str | Path,
    out: str | Path,
    *,
    evaluation: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    keep_evaluation: bool = True,
) -> PolicyContract:
    """Re-export an ONNX policy with a full contract (upgrading schema-0 metadata).

    A file without any contract needs n_step, obs_mode and tick_hz in `overrides`. The
    source's evaluation is carried over if `keep_evaluation` (and no `evaluation` is given).
    """
    model = load_model(src)
    meta = {p.key: p.value for p in model.metadata_props}
    try:
        old = PolicyContract.from_metadata(meta)
    except PolicyLoadError as exc:
        raise ExportError(f"{src}: {exc}") from exc
    try:
        check_interface(model, old.history_len if old is not None else 0)
    except ExportError as exc:
        raise ExportError(f"{src}: {exc}") from exc
    fields: dict[str, Any] = {}
    if old is not None:
        fields = {k: getattr(old, k) for k in PolicyContract.__dataclass_fields__}
    fields.update({k: v for k, v in (overrides or {}).items() if v is not None})
    missing = [k for k in ("n_step", "obs_mode", "tick_hz") if k not in fields]
    if missing:
        opts = ", ".join("--" + m.replace("_", "-") for m in missing)
        raise ExportError(f"{src} has no policy contract; give {opts}")
    fields.setdefault("obs_layout", _layout())
    if not fields.get("terrain"):
        fields["terrain"] = terrain_from_metadata(meta)
    if not keep_evaluation:
        fields["evaluation"] = None
    if not fields.get("reward"):
        fields["reward"] = reward_constants()
    fields["opset"] = OPSET
    fields["schema"] = SCHEMA_HISTORY if fields.get("history") else SCHEMA
    if evaluation is not None:
        fields["evaluation"] = _load_evaluation(Path(evaluation))
    contract = PolicyContract(**fields)
    attach_contract(model, contract)
    onnx.save(model, str(out))
    return contract


def torch_module(checkpoint: str | Path) -> Any:
    """The exact torch module that to_onnx exports (normalisation + mean MLP + clip), in eval
    mode; used by the parity check."""
    from rat_hil.training import to_onnx

    _, cfg, model, rms = to_onnx.load_trained(checkpoint)
    # _Deployed is to_onnx's wrapper; reused so that parity tests the graph that ships.
    return to_onnx._Deployed(model.mu, rms.mean, rms.std, cfg.obs_clip).eval()


def _layout() -> tuple[str, ...]:
    from rat_hil.core.state import OBS_LAYOUT

    return OBS_LAYOUT
