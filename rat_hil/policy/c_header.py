"""policy.h of the generated C policy: its sizes, id, contract and reward macros and the
`<prefix>_run` declaration (rat_hil.policy.to_c puts it together with policy.c)."""

from __future__ import annotations

import math

from rat_hil.core.contract import PolicyContract
from rat_hil.policy.c_graph import Mlp
from rat_hil.policy.c_literals import c_float


def prefix_to_header(prefix: str) -> str:
    return "policy.h" if prefix == "ratfw_policy" else f"{prefix}.h"


def run_signature(prefix: str, n_history: int) -> str:
    """The parameters of `<prefix>_run`, the same in the declaration and the definition."""
    P = prefix.upper()
    hist_arg = f"const float hist[{P}_N_HISTORY], " if n_history else ""
    return f"const float in[{P}_N_IN], {hist_arg}float out[{P}_N_OUT]"


def _wrap_comment(text: str, width: int = 92) -> list[str]:
    words, lines, line = text.split(" "), [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > width:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}" if line else w
    lines.append(line)
    return ["/* " + lines[0], *(" * " + x for x in lines[1:]), " */"]


def _reward_macros(P: str, contract: PolicyContract) -> list[str]:
    """The reward constants of eq. 7-11 (part of the state) for on-board state building."""
    r = contract.reward
    need = ("w_vel", "k_trap", "w_energy", "t_vel_m_s", "trap_air_s", "fall_tilt_deg", "u_dir")
    if not all(k in r for k in need):
        return ["/* no reward constants in the contract: autonomous mode unavailable */"]
    cluster_s = contract.n_step / contract.tick_hz
    # Same conversion as rat_hil.core.config.TimingConfig.seconds_to_clusters.
    trap = max(1, math.ceil(float(r["trap_air_s"]) / cluster_s - 1e-9))
    u = [float(v) for v in r["u_dir"]]
    return [
        "",
        "/* Reward constants (paper eq. 7-11, rat_hil.core.config.RewardConfig); the reward of the",
        " * last cluster is state entry 8, so on-board state building needs them. */",
        f"#define {P}_HAS_REWARD 1",
        f"#define {P}_W_VEL {c_float(r['w_vel'])}",
        f"#define {P}_K_TRAP {c_float(r['k_trap'])}",
        f"#define {P}_W_ENERGY {c_float(r['w_energy'])}",
        f"#define {P}_T_VEL {c_float(r['t_vel_m_s'])}",
        f"#define {P}_TRAP_CLUSTERS {trap}u /* {r['trap_air_s']} s of no contact */",
        f"#define {P}_FALL_COS {c_float(math.cos(math.radians(float(r['fall_tilt_deg']))))}"
        f" /* cos({r['fall_tilt_deg']} deg) */",
        f"#define {P}_U_DIR_X {c_float(u[0])}",
        f"#define {P}_U_DIR_Y {c_float(u[1])}",
        f"#define {P}_U_DIR_Z {c_float(u[2])}",
    ]


def policy_header(
    mlp: Mlp,
    head: list[str],
    *,
    prefix: str,
    contract: PolicyContract | None,
    policy_id: str,
) -> str:
    """The text of policy.h; `head` is the generated-file comment both files start with."""
    P = prefix.upper()
    n_hist = mlp.n_history
    n_state = mlp.n_in - n_hist
    h = [*head, f"#ifndef {P}_H", f"#define {P}_H", ""]
    h.append(f"#define {P}_N_IN {n_state}")
    h.append(f"#define {P}_N_OUT {mlp.n_out}")
    if n_hist:
        k_hist = contract.history_len if contract is not None and contract.history else 0
        h += [
            "/* History input (rat_hil.core.history): the last HISTORY_LEN cluster states, each",
            " * laid out as the state, newest first; at an episode's first state every slot",
            " * holds that state. */",
            f"#define {P}_N_HISTORY {n_hist}",
            f"#define {P}_HISTORY_LEN {k_hist or n_hist // max(n_state, 1)}",
        ]
    h.append(f"#define {P}_N_PARAMS {mlp.n_params()}")
    h.append(f"#define {P}_MACS {mlp.macs()}")
    if policy_id:
        h.append(f'#define {P}_ID "{policy_id}"')
    if contract is not None:
        h += [
            "",
            "/* Policy contract (see docs/policy-contract.md): the firmware must run with these",
            " * settings and build the state in this order. */",
            f"#define {P}_N_STEP {contract.n_step}",
            f"#define {P}_TICK_HZ {c_float(contract.tick_hz)}",
            f'#define {P}_OBS_MODE "{contract.obs_mode}"',
            f"#define {P}_OBS_MODE_MEAN {1 if contract.obs_mode == 'mean' else 0}",
            f"#define {P}_OBS_MODE_ESTIMATED {1 if contract.obs_mode == 'estimated' else 0}",
            f"#define {P}_ACTION_SCALE_RAD {c_float(contract.action_scale_rad)}",
            *_wrap_comment(
                "state layout: " + ", ".join(f"{i}={n}" for i, n in enumerate(contract.obs_layout))
            ),
            *_reward_macros(P, contract),
        ]
    h += [
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        "/* out = policy(in): raw state s_t (eq. 6) -> normalised action in [-1, 1].",
        " * Uses static scratch buffers: not reentrant, call from one context; in and out",
        " * must not overlap. */",
        f"void {prefix}_run({run_signature(prefix, n_hist)});",
        "",
        f"#ifdef {P}_TEST_HOOKS",
        "/* The activation's tanh, for measuring its error (tests only). */",
        f"float {prefix}_tanh_test(float x);",
        "#endif",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        f"#endif /* {P}_H */",
        "",
    ]
    return "\n".join(h)
