#!/usr/bin/env python3
"""CleanRL-style discrete SAC (PyTorch) on the buoy-winch task: 'time to target' baseline.

  python3 bench/python/sac_buoy_torch.py --wall-cap 900 --extra 120 [--env env2]

Environment: buoy_env_ref (same folder), n envs stepped together (BuoyEnvBatch, autoreset),
training mode env2 (or env1); with --backend buoy, the project's own simulator through its Python
package (buoy.BuoyVectorEnv, same-step autoreset; path errors from buoy.BuoyEnv).  Observation: the spec's 11 values, fixed scaling
(velocities times 1/v_max; everything else as is), cast to float32.
Reward: reward_scale * (r_base + mu * min(streak, bonus_cap) + r_rope) (bonus_cap None =
uncapped = the spec's total; the env's own bonus_cap switch is used).  Truncation at 100 steps
is bootstrapped (done = terminated = always False here).
Agent: actor + twin critics + target critics, MLP 11-256-256-5 (ReLU); Adam (eps 1e-4) lr 3e-4
for all three; batch 256; gamma 0.99; polyak tau 0.005 every update; learned temperature with
target entropy = scale * log 5 (scale 0.5 default); 1 gradient update per env step (an env
step = one transition of one env) after 2000 random env steps; torch.set_num_threads(1).
Eval every 2500 env steps: greedy policy, BuoyEnv('path1') and BuoyEnv('path2'), 100 steps
each; error = mean over the 100 steps of obs[4] (buoy-robot horizontal distance).
Stops at --wall-cap s, or --extra s after both errors first reach <= --target (whichever first).
Prints ONE JSON line on stdout (progress on stderr); --out also writes it to a file.
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from buoy_env_ref import BuoyEnv, BuoyEnvBatch  # noqa: E402

OBS_DIM, N_ACT = 11, 5
# [x_b, y_b, x_r, y_r, D_br, v_bx, v_by, v_rx, v_ry, |v_b|, ag_b]
OBS_SCALE = np.array([1, 1, 1, 1, 1, 2, 2, 5, 5, 2, 1], dtype=np.float32)


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def prep(obs):
    return (np.asarray(obs, dtype=np.float32) * OBS_SCALE).astype(np.float32)


def mlp():
    return nn.Sequential(nn.Linear(OBS_DIM, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
                         nn.Linear(256, N_ACT))


class Replay:
    def __init__(self, cap, seed):
        self.cap = cap
        self.obs = np.zeros((cap, OBS_DIM), np.float32)
        self.nobs = np.zeros((cap, OBS_DIM), np.float32)
        self.act = np.zeros(cap, np.int64)
        self.rew = np.zeros(cap, np.float32)
        self.done = np.zeros(cap, np.float32)
        self.i = 0
        self.n = 0
        self.rng = np.random.default_rng(seed)

    def add_batch(self, o, a, r, no, d):
        k = len(a)
        idx = (self.i + np.arange(k)) % self.cap
        self.obs[idx], self.act[idx], self.rew[idx], self.nobs[idx], self.done[idx] = o, a, r, no, d
        self.i = (self.i + k) % self.cap
        self.n = min(self.n + k, self.cap)

    def sample(self, bs):
        idx = self.rng.integers(0, self.n, bs)
        return (torch.from_numpy(self.obs[idx]), torch.from_numpy(self.act[idx]),
                torch.from_numpy(self.rew[idx]), torch.from_numpy(self.nobs[idx]),
                torch.from_numpy(self.done[idx]))


class SAC:
    def __init__(self, args):
        self.actor = mlp()
        self.q1, self.q2 = mlp(), mlp()
        self.q1_t, self.q2_t = mlp(), mlp()
        self.q1_t.load_state_dict(self.q1.state_dict())
        self.q2_t.load_state_dict(self.q2.state_dict())
        self.q_opt = torch.optim.Adam(list(self.q1.parameters()) + list(self.q2.parameters()),
                                      lr=args.lr, eps=1e-4)
        self.pi_opt = torch.optim.Adam(self.actor.parameters(), lr=args.lr, eps=1e-4)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.a_opt = torch.optim.Adam([self.log_alpha], lr=args.lr, eps=1e-4)
        self.target_entropy = args.target_entropy_scale * math.log(N_ACT)
        self.gamma, self.tau = args.gamma, args.tau
        self.online = list(self.q1.parameters()) + list(self.q2.parameters())
        self.target = list(self.q1_t.parameters()) + list(self.q2_t.parameters())

    @torch.no_grad()
    def act_batch(self, obs):
        logits = self.actor(torch.from_numpy(obs))
        return torch.distributions.Categorical(logits=logits).sample().numpy()

    @torch.no_grad()
    def act_greedy(self, obs):
        return int(self.actor(torch.from_numpy(obs).unsqueeze(0)).argmax(-1))

    def update(self, batch):
        o, a, r, no, d = batch
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            nlogp = F.log_softmax(self.actor(no), -1)
            np_ = nlogp.exp()
            qt = torch.min(self.q1_t(no), self.q2_t(no))
            v_next = (np_ * (qt - alpha * nlogp)).sum(-1)
            y = r + self.gamma * (1.0 - d) * v_next
        q1 = self.q1(o).gather(1, a[:, None]).squeeze(1)
        q2 = self.q2(o).gather(1, a[:, None]).squeeze(1)
        q_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_opt.step()

        logp = F.log_softmax(self.actor(o), -1)
        p = logp.exp()
        with torch.no_grad():
            qmin = torch.min(self.q1(o), self.q2(o))
        pi_loss = (p * (alpha * logp - qmin)).sum(-1).mean()
        self.pi_opt.zero_grad(set_to_none=True)
        pi_loss.backward()
        self.pi_opt.step()

        ent = -(p.detach() * logp.detach()).sum(-1)
        a_loss = (self.log_alpha.exp() * (ent - self.target_entropy)).mean()
        self.a_opt.zero_grad(set_to_none=True)
        a_loss.backward()
        self.a_opt.step()

        with torch.no_grad():
            torch._foreach_lerp_(self.target, self.online, self.tau)
        return alpha, ent


class BuoyBackend:
    """The project's own simulator through its Python package (``pip install`` the wheel
    python/ builds), behind the NumPy reference's interface as this script uses it."""

    def __init__(self, n, mode, seed, mu, bonus_cap):
        import buoy

        self._buoy = buoy
        self._kw = {"mu": mu, **({"bonus_cap": bonus_cap} if bonus_cap is not None else {})}
        self.env = buoy.BuoyVectorEnv(n, env=mode, seed=seed, **self._kw)
        self.seed = seed

    def reset(self):
        obs, _ = self.env.reset(seed=self.seed)
        return obs

    def step(self, act):
        obs, rew, term, trunc, info = self.env.step(act)
        final = np.stack(info["final_obs"]) if trunc.any() else obs
        return obs, {"r": rew}, term, trunc, {"final_obs": final}

    def path_env(self, mode):
        env = self._buoy.BuoyEnv(mode, **self._kw)

        class Path:
            def reset(self):
                return env.reset(seed=0)[0]

            def step(self, a):
                return env.step(a)

        return Path()


def evaluate(agent, mode, path_env=BuoyEnv):
    """Mean path error of the greedy policy; `path_env(mode)` makes the evaluation env."""
    env = path_env(mode)
    o = env.reset()
    dists = []
    for _ in range(100):
        o, _, term, trunc, _ = env.step(agent.act_greedy(prep(o)))
        dists.append(float(o[4]))
        if term or trunc:
            break
    return float(np.mean(dists))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env", default="env2", choices=["env1", "env2"])
    ap.add_argument("--variant", default="env2_mu1")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--tau", type=float, default=0.005)
    ap.add_argument("--target-entropy-scale", type=float, default=0.5)
    ap.add_argument("--learning-starts", type=int, default=2000)
    ap.add_argument("--buffer", type=int, default=1_000_000)
    ap.add_argument("--mu", type=float, default=1.0)
    ap.add_argument("--reward-scale", type=float, default=1.0)
    ap.add_argument("--bonus-cap", type=int, default=None)
    ap.add_argument("--eval-every", type=int, default=2500)
    ap.add_argument("--target", type=float, default=0.05)
    ap.add_argument("--wall-cap", type=float, default=900.0)
    ap.add_argument("--extra", type=float, default=120.0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--backend", default="numpy", choices=["numpy", "buoy"],
                    help="numpy: buoy_env_ref (this folder); buoy: the project's Python package")
    args = ap.parse_args()

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    load_before = loadavg()
    agent = SAC(args)
    buf = Replay(args.buffer, args.seed)
    path_env = BuoyEnv
    if args.backend == "buoy":
        envs = BuoyBackend(args.n_envs, args.env, args.seed, args.mu, args.bonus_cap)
        path_env = envs.path_env
    else:
        envs = BuoyEnvBatch(args.n_envs, args.env, seed=args.seed, mu=args.mu, autoreset=True,
                            bonus_cap=args.bonus_cap)
    obs = prep(envs.reset())

    t0 = time.perf_counter()
    deadline = args.wall_cap
    steps = updates = 0
    next_eval = args.eval_every
    curve = []
    solved = None
    best = {"path1": float("inf"), "path2": float("inf"), "max_of_both": float("inf")}
    alpha_v, ent_v = 1.0, float("nan")
    ep_ret, ep_rets = np.zeros(args.n_envs), []
    t_upd = 0.0
    while True:
        if steps < args.learning_starts:
            act = rng.integers(0, N_ACT, args.n_envs)
        else:
            act = agent.act_batch(obs)
        nobs_raw, rew, term, trunc, info = envs.step(act)
        r = args.reward_scale * rew["r"]
        ep_ret += rew["r"]
        nobs = prep(info["final_obs"] if trunc[0] else nobs_raw)
        buf.add_batch(obs, act, r.astype(np.float32), nobs, term.astype(np.float32))
        if trunc[0]:
            ep_rets.extend(ep_ret.tolist())
            ep_ret[:] = 0.0
        obs = prep(nobs_raw)
        steps += args.n_envs
        if steps >= args.learning_starts:
            tu = time.perf_counter()
            ents = []
            for _ in range(args.n_envs):
                a_, e_ = agent.update(buf.sample(args.batch))
                ents.append(e_)
            updates += args.n_envs
            t_upd += time.perf_counter() - tu
            alpha_v, ent_v = float(a_), float(torch.cat(ents).mean())
        if steps >= next_eval:
            next_eval += args.eval_every
            e1, e2 = evaluate(agent, "path1", path_env), evaluate(agent, "path2", path_env)
            wall = time.perf_counter() - t0
            rec = {"env_steps": steps, "wall_s": round(wall, 2), "path1": round(e1, 4),
                   "path2": round(e2, 4), "alpha": round(alpha_v, 5), "entropy": round(ent_v, 4),
                   "updates": updates,
                   "train_ep_return": round(float(np.mean(ep_rets[-args.n_envs * 4:])), 3)
                   if ep_rets else None}
            curve.append(rec)
            log(json.dumps(rec))
            best["path1"] = min(best["path1"], e1)
            best["path2"] = min(best["path2"], e2)
            if max(e1, e2) < best["max_of_both"]:
                best["max_of_both"] = max(e1, e2)
                best["at"] = {"env_steps": steps, "wall_s": round(wall, 2), "path1": e1, "path2": e2}
            if solved is None and e1 <= args.target and e2 <= args.target:
                solved = {"env_steps": steps, "wall_s": round(wall, 2), "path1": e1, "path2": e2}
                deadline = min(args.wall_cap, wall + args.extra)
                log("SOLVED", solved)
        if time.perf_counter() - t0 >= deadline:
            break
    wall = time.perf_counter() - t0
    res = {
        "bench": "sac_buoy_torch", "variant": args.variant, "config": vars(args),
        "torch": torch.__version__, "threads": torch.get_num_threads(),
        "loadavg_before": load_before, "loadavg_after": loadavg(), "cpu_count": os.cpu_count(),
        "wall_s": round(wall, 2), "env_steps": steps, "updates": updates,
        "env_steps_per_s": round(steps / wall, 1),
        "updates_per_s_in_update_loop": round(updates / t_upd, 1) if t_upd > 0 else None,
        "solved": solved, "time_to_target_s": solved["wall_s"] if solved else None,
        "steps_to_target": solved["env_steps"] if solved else None,
        "best": best, "curve": curve,
    }
    line = json.dumps(res)
    print(line, flush=True)
    if args.out:
        with open(args.out, "w") as f:
            f.write(line + "\n")


if __name__ == "__main__":
    main()
