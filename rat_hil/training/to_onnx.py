"""Minimal torch -> ONNX export of a trained time-cluster policy.

    python -m rat_hil.training.to_onnx RUN_DIR/checkpoint.pt OUT.onnx

Graph: input "state" (batch, 23) float32, the raw state s_t of eq. 6; the running
observation normalisation of training is baked in ((s - mean) / std, clipped); output
"action" (batch, 8) = the deterministic Gaussian mean clipped to [-1, 1]. The contract
(N_step, obs mode, tick rate, training command, code revision, seed, evaluation result) is
stored in metadata_props as the full policy contract (rat_hil.core.contract,
docs/policy-contract.md).
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import onnx
import torch
from torch import nn

from rat_hil.policy.onnx_interface import OPSET, attach_contract

if TYPE_CHECKING:
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.model import ActorCritic
    from rat_hil.training.normalizer import RunningMeanStd


class _Deployed(nn.Module):
    def __init__(self, mu: nn.Module, mean: np.ndarray, std: np.ndarray, clip: float) -> None:
        super().__init__()
        self.mu = mu
        self.register_buffer("obs_mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("obs_std", torch.as_tensor(std, dtype=torch.float32))
        self.clip = float(clip)

    def forward(self, state: torch.Tensor, history: torch.Tensor | None = None) -> torch.Tensor:
        if history is not None:  # the learner's observation: s_t, then the ring
            state = torch.cat([state, history], dim=-1)
        x = ((state - self.obs_mean) / self.obs_std).clamp(-self.clip, self.clip)
        return self.mu(x).clamp(-1.0, 1.0)


def code_revision() -> str:
    """git HEAD of the repo this file lives in, or "unknown" outside a checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def export_policy(
    model: Any,
    rms: Any,
    path: str | Path,
    *,
    n_step: int,
    obs_mode: str,
    tick_hz: float,
    obs_clip: float,
    metadata: dict[str, str] | None = None,
    history: int = 0,
) -> Path:
    """Write `model.mu` with `rms` normalisation as ONNX at `path`; returns the path.
    `history`: K > 0 for a policy that observes s_t and the ring of its last K states (the
    graph's second input "history", concatenated after s_t as in training)."""
    from rat_hil.core.config import N_SERVOS, STATE_SIZE
    from rat_hil.core.contract import SCHEMA, SCHEMA_HISTORY
    from rat_hil.core.history import HISTORY_INPUT, history_spec
    from rat_hil.core.state import OBS_LAYOUT

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n_obs = STATE_SIZE * (1 + history)
    net = _Deployed(model.mu, rms.mean, rms.std, obs_clip).eval()
    args: tuple[torch.Tensor, ...] = (torch.zeros(1, STATE_SIZE),)
    names = ["state"]
    if history:
        args, names = (*args, torch.zeros(1, n_obs - STATE_SIZE)), [*names, HISTORY_INPUT]
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter warns that it is legacy
        torch.onnx.export(
            net,
            args,
            buf,
            input_names=names,
            output_names=["action"],
            opset_version=OPSET,
            dynamo=False,
            dynamic_axes={**{n: {0: "batch"} for n in names}, "action": {0: "batch"}},
        )
    proto = onnx.load_from_string(buf.getvalue())
    # The full policy contract (rat_hil.core.contract), the one schema that deploy checks.
    from rat_hil.core.contract import PolicyContract, reward_constants, terrain_from_metadata

    extra = dict(metadata or {})
    evaluation = extra.pop("evaluation", None)
    seed = extra.pop("seed", None)
    contract = PolicyContract(
        obs_layout=tuple(OBS_LAYOUT),
        n_step=int(n_step),
        obs_mode=obs_mode,
        tick_hz=float(tick_hz),
        n_servos=N_SERVOS,
        obs_normalisation="baked_in",
        obs_mean=tuple(float(v) for v in np.asarray(rms.mean).reshape(n_obs)),
        obs_std=tuple(float(v) for v in np.asarray(rms.std).reshape(n_obs)),
        obs_clip=float(obs_clip),
        reward=reward_constants(),
        terrain=terrain_from_metadata(extra),  # the scene of the train_config
        training_command=str(extra.pop("training_command", "")),
        code_revision=code_revision(),
        seed=int(seed) if seed is not None else None,
        evaluation=json.loads(evaluation) if isinstance(evaluation, str) else evaluation,
        opset=OPSET,
        history=history_spec(history),
        schema=SCHEMA_HISTORY if history else SCHEMA,
    )
    del proto.metadata_props[:]
    for key, value in extra.items():  # training bookkeeping: train_config, clusters, wall
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, str(value)
    attach_contract(proto, contract)
    path.write_bytes(proto.SerializeToString())
    return path


def load_trained(
    checkpoint: str | Path,
) -> tuple[dict[str, Any], TrainConfig, ActorCritic, RunningMeanStd]:
    """A training checkpoint (rat_hil.training): its dict, its TrainConfig, and its
    ActorCritic and RunningMeanStd restored."""
    from rat_hil.core.config import N_SERVOS
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.model import ActorCritic
    from rat_hil.training.normalizer import RunningMeanStd

    d = torch.load(checkpoint, weights_only=False)
    cfg = TrainConfig.from_dict(d["config"])
    model = ActorCritic(cfg.n_obs, N_SERVOS, cfg.hidden, cfg.log_std_init)
    model.load_state_dict(d["model"])
    rms = RunningMeanStd((cfg.n_obs,))
    rms.load_state_dict(d["rms"])
    return d, cfg, model, rms


def export_checkpoint(
    checkpoint: str | Path, out: str | Path, extra: dict[str, str] | None = None
) -> Path:
    """Export a training checkpoint (rat_hil.training) without re-running training."""
    d, cfg, model, rms = load_trained(checkpoint)
    meta = {
        "training_command": d.get("command", ""),
        "seed": str(cfg.seed),
        "train_config": json.dumps(cfg.as_dict()),
        "train_clusters": str(d["clusters"]),
        **(extra or {}),
    }
    return export_trained_policy(model, rms, out, cfg, meta)


def export_trained_policy(
    model: ActorCritic,
    rms: RunningMeanStd,
    path: str | Path,
    cfg: TrainConfig,
    metadata: dict[str, str],
) -> Path:
    """export_policy with the contract's timing, observation and history from the run's
    TrainConfig."""
    return export_policy(
        model,
        rms,
        path,
        n_step=cfg.n_step,
        obs_mode=cfg.obs_mode,
        tick_hz=cfg.tick_hz,
        obs_clip=cfg.obs_clip,
        metadata=metadata,
        history=cfg.history,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("checkpoint", type=Path)
    p.add_argument("out", type=Path)
    args = p.parse_args()
    print(export_checkpoint(args.checkpoint, args.out))


if __name__ == "__main__":
    main()
