"""Writes the golden path trajectories of the NumPy reference into sim/tests/golden/.

For path1 and path2 and three action sequences each (all zero; ``default_rng(7).integers(0, 5,
100)``; the exhaustive-MPC controller's own actions) one JSON file with, after reset and after
every step: the 11-value observation, l = [L_AB, L_BC(A), L_BC(L)], |R_BC|, h_r, and the reward
components for mu = 1 and mu = 5.  Path modes draw no random numbers, so the files pin the
physics alone.  The batched coding replays every file as a self-check (must agree to 1e-12).

Run: python3 gen_golden.py [OUT_DIR]   (default: sim/tests/golden of this repository)
"""

from __future__ import annotations

import json
import math
import os
import sys

import numpy as np

import buoy_env_ref as ref

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_OUT = os.path.normpath(os.path.join(HERE, "..", "..", "sim", "tests", "golden"))


def rollout(mode: str, actions, mu: float):
    env = ref.BuoyEnv(mode, mu=mu)
    obs = env.reset()
    rec = {
        "reset": {"obs": obs.tolist(), "l": env.lengths[:3].tolist(),
                  "r_bc_len": float(env.lengths[3]), "depth": env.h},
        "obs": [], "l": [], "r_bc_len": [], "depth": [],
        "rewards": {k: [] for k in ("r_base", "r_bonus", "r_rope", "r")},
    }
    wall_margin, ag_plus_one = math.inf, 0
    for a in actions:
        obs, rew, _, trunc, info = env.step(a)
        rec["obs"].append(obs.tolist())
        rec["l"].append(info["l"].tolist())
        rec["r_bc_len"].append(info["r_bc_len"])
        rec["depth"].append(info["depth"])
        for k in rec["rewards"]:
            rec["rewards"][k].append(rew[k])
        wall_margin = min(wall_margin, 1.0 - float(np.max(np.abs(env.bp))))
        ag_plus_one += int(obs[6] == 0.0 and obs[5] < 0.0)
    assert trunc
    e = np.array([o[4] for o in rec["obs"]])
    rec["margins"] = {
        "min_abs_D_minus_0.05": float(np.min(np.abs(e - 0.05))),
        "min_buoy_wall_distance": wall_margin,
        "steps_with_v_by_zero_and_v_bx_negative": ag_plus_one,
    }
    return rec


def mpc_actions(mode: str):
    env = ref.BuoyEnv(mode)
    actions, _, _ = ref.run_episode(env, ref.mpc_action)
    return actions


def replay_batch(mode: str, actions, rec) -> float:
    env = ref.BuoyEnvBatch(1, mode)
    obs = env.reset()
    worst = float(np.max(np.abs(obs[0] - rec["reset"]["obs"])))
    for t, a in enumerate(actions):
        obs, rew, *_ = env.step(np.array([a]))
        worst = max(worst, float(np.max(np.abs(obs[0] - rec["obs"][t]))),
                    float(np.max(np.abs(env.lengths[0, :3] - rec["l"][t]))),
                    abs(float(env.lengths[0, 3]) - rec["r_bc_len"][t]),
                    abs(float(rew["r"][0]) - rec["rewards"]["r"][t]))
    return worst


def main() -> None:
    out_dir = sys.argv[1] if len(sys.argv) > 1 else DEFAULT_OUT
    os.makedirs(out_dir, exist_ok=True)
    sequences = {
        "zero": lambda mode: [0] * 100,
        "random7": lambda mode: np.random.default_rng(7).integers(0, 5, 100).tolist(),
        "mpc": mpc_actions,
    }
    for mode in ("path1", "path2"):
        for name, make in sequences.items():
            actions = [int(a) for a in make(mode)]
            r1, r5 = rollout(mode, actions, 1.0), rollout(mode, actions, 5.0)
            assert r1["obs"] == r5["obs"] and r1["l"] == r5["l"]  # mu touches the bonus only
            e = np.array([o[4] for o in r1["obs"]])
            doc = {
                "format": "buoy-golden-v1",
                "mode": mode,
                "sequence": name,
                "actions": actions,
                "reset": r1["reset"],
                "obs": r1["obs"],
                "l": r1["l"],
                "r_bc_len": r1["r_bc_len"],
                "depth": r1["depth"],
                "rewards_mu1": r1["rewards"],
                "rewards_mu5": r5["rewards"],
                "tracking_error": float(e.mean()),
                "steady_error": float(e[20:].mean()),
                "margins": r1["margins"],
            }
            worst = replay_batch(mode, actions, r1)
            assert worst < 1e-12, (mode, name, worst)
            path = os.path.join(out_dir, f"{mode}_{name}.json")
            with open(path, "w") as f:
                json.dump(doc, f)
                f.write("\n")
            print(f"{path}: tracking {doc['tracking_error']:.5f}, batch replay max diff "
                  f"{worst:.1e}, margins {doc['margins']}")


if __name__ == "__main__":
    main()
