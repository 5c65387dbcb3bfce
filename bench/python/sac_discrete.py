#!/usr/bin/env python3
"""Reference discrete SAC (Christodoulou 2019) in a single file, CleanRL style, on a
gymnasium toy: 2-D point mass (MPE physics) that must reach a target.

Self-contained: prints ONE JSON line with the results on stdout (progress on stderr).

  venv/bin/python sac_discrete.py --mode throughput           # steps/s, updates/s (3 reps)
  venv/bin/python sac_discrete.py --mode train --seed 1        # time to mean dist < 0.05

Env "PointTarget-v0" (obs dim 16, Discrete(5)):
  MPE physics: dt 0.1, damping 0.25, mass 1, accel 5; action 0 noop, 1 -x, 2 +x, 3 -y, 4 +y
  (unit force * accel); p += v*dt ; v = v*(1-damping) + F/m*dt   (same order as MPE)
  start: agent ~ U[-1,1]^2, target ~ U[-0.9,0.9]^2 (as MPE simple); episode = 50 steps
  (time-limit truncation, bootstrapped through); reward = -|target - p|
  obs = [p(2), v(2), target-p(2), target(2), |target-p|(1), prev action one-hot(5),
         t/T(1), |v|(1)]  -> 16 floats
Agent: actor + twin critics (+ target critics), each MLP 16-256-256-5 (ReLU); Adam lr 1e-4
  for actor, critics and temperature; batch 64; gamma 0.99; auto temperature with target
  entropy = scale * log(5) (scale 0.89 default, --target-entropy-scale 0.98 = paper);
  polyak tau 0.005 every update; 1 gradient update per env step after 1000 random steps;
  replay buffer 1e6 (numpy ring buffer); torch.set_num_threads(2).
Metric for "solved": greedy (argmax) policy, 20 eval episodes every --eval-every env steps,
  mean distance-to-target at the LAST step of the episode < 0.05.
"""
import argparse
import json
import math
import os
import platform
import statistics
import sys
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

OBS_DIM = 16
N_ACT = 5


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


# ----------------------------------------------------------------------------- env
class PointTargetEnv(gym.Env):
    metadata = {"render_modes": []}
    DT, DAMPING, MASS, ACCEL, EP_LEN = 0.1, 0.25, 1.0, 5.0, 50
    DIRS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.float64)

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Discrete(N_ACT)
        self.p = np.zeros(2)
        self.v = np.zeros(2)
        self.target = np.zeros(2)
        self.prev_a = 0
        self.t = 0

    def _obs(self):
        rel = self.target - self.p
        o = np.empty(OBS_DIM, dtype=np.float32)
        o[0:2] = self.p
        o[2:4] = self.v
        o[4:6] = rel
        o[6:8] = self.target
        o[8] = math.sqrt(rel[0] * rel[0] + rel[1] * rel[1])
        o[9:14] = 0.0
        o[9 + self.prev_a] = 1.0
        o[14] = self.t / self.EP_LEN
        o[15] = math.sqrt(self.v[0] * self.v[0] + self.v[1] * self.v[1])
        return o

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.p = self.np_random.uniform(-1, 1, 2)
        self.v = np.zeros(2)
        self.target = self.np_random.uniform(-0.9, 0.9, 2)
        self.prev_a = 0
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        a = int(action)
        f = self.DIRS[a] * self.ACCEL
        self.p = self.p + self.v * self.DT
        self.v = self.v * (1.0 - self.DAMPING) + (f / self.MASS) * self.DT
        self.prev_a = a
        self.t += 1
        obs = self._obs()
        dist = float(obs[8])
        return obs, -dist, False, self.t >= self.EP_LEN, {"dist": dist}


# ----------------------------------------------------------------------------- agent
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

    def add(self, o, a, r, no, d):
        i = self.i
        self.obs[i] = o
        self.act[i] = a
        self.rew[i] = r
        self.nobs[i] = no
        self.done[i] = d
        self.i = (i + 1) % self.cap
        self.n = min(self.n + 1, self.cap)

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
                                      lr=args.lr)
        self.pi_opt = torch.optim.Adam(self.actor.parameters(), lr=args.lr)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.a_opt = torch.optim.Adam([self.log_alpha], lr=args.lr)
        self.target_entropy = args.target_entropy_scale * math.log(N_ACT)
        self.gamma, self.tau = args.gamma, args.tau
        self.online = list(self.q1.parameters()) + list(self.q2.parameters())
        self.target = list(self.q1_t.parameters()) + list(self.q2_t.parameters())

    @torch.no_grad()
    def act(self, obs, greedy=False):
        logits = self.actor(torch.from_numpy(obs).unsqueeze(0))
        if greedy:
            return int(logits.argmax(-1))
        return int(torch.distributions.Categorical(logits=logits).sample())

    def update(self, batch):
        o, a, r, no, d = batch
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            nlogits = self.actor(no)
            nlogp = F.log_softmax(nlogits, -1)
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

        logits = self.actor(o)
        logp = F.log_softmax(logits, -1)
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
        return float(q_loss.detach()), float(pi_loss.detach()), float(alpha), float(ent.mean())


# ----------------------------------------------------------------------------- loops
def evaluate(agent, n_ep, seed):
    env = PointTargetEnv()
    finals = []
    for k in range(n_ep):
        o, _ = env.reset(seed=seed + k)
        done = False
        while not done:
            o, r, term, trunc, info = env.step(agent.act(o, greedy=True))
            done = term or trunc
        finals.append(info["dist"])
    return float(np.mean(finals))


def bench_env(steps, seed):
    env = PointTargetEnv()
    env.reset(seed=seed)
    acts = np.random.default_rng(seed).integers(0, N_ACT, steps)
    t0 = time.perf_counter()
    for i in range(steps):
        _, _, term, trunc, _ = env.step(acts[i])
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def fill(agent, buf, env, n, seed):
    o, _ = env.reset(seed=seed)
    for _ in range(n):
        a = env.action_space.sample()
        no, r, term, trunc, _ = env.step(a)
        buf.add(o, a, r, no, float(term))
        o = no if not (term or trunc) else env.reset()[0]
    return o


def bench_updates(args, n, seed):
    torch.manual_seed(seed)
    agent, buf, env = SAC(args), Replay(100_000, seed), PointTargetEnv()
    env.action_space.seed(seed)
    fill(agent, buf, env, 5000, seed)
    for _ in range(50):
        agent.update(buf.sample(args.batch))
    t0 = time.perf_counter()
    for _ in range(n):
        agent.update(buf.sample(args.batch))
    return n / (time.perf_counter() - t0)


def bench_loop(args, n, seed):
    """Whole training loop (policy act + env step + buffer add + 1 update) after warm-up."""
    torch.manual_seed(seed)
    agent, buf, env = SAC(args), Replay(100_000, seed), PointTargetEnv()
    env.action_space.seed(seed)
    o = fill(agent, buf, env, args.learning_starts, seed)
    t0 = None
    for i in range(n + 50):
        if i == 50:
            t0 = time.perf_counter()
        a = agent.act(o)
        no, r, term, trunc, _ = env.step(a)
        buf.add(o, a, r, no, float(term))
        o = no if not (term or trunc) else env.reset()[0]
        agent.update(buf.sample(args.batch))
    return n / (time.perf_counter() - t0)


def bench_inference(args, n, seed):
    """Greedy policy inference at batch 1 (one observation in, one action out), in µs."""
    torch.manual_seed(seed)
    agent = SAC(args)
    obs = np.random.default_rng(seed).standard_normal(OBS_DIM).astype(np.float32)
    with torch.no_grad():
        for _ in range(200):
            agent.act(obs, greedy=True)
        t0 = time.perf_counter()
        for _ in range(n):
            agent.act(obs, greedy=True)
    return (time.perf_counter() - t0) / n * 1e6


def throughput(args):
    res = {"env_only_random_steps_per_s": [], "updates_only_per_s": [],
           "loop_env_steps_per_s": [], "inference_batch1_us": [], "loads": []}
    for r in range(args.reps):
        la0 = loadavg()
        res["env_only_random_steps_per_s"].append(round(bench_env(args.env_steps, r), 1))
        res["updates_only_per_s"].append(round(bench_updates(args, args.updates, r), 1))
        res["loop_env_steps_per_s"].append(round(bench_loop(args, args.loop_steps, r), 1))
        res["inference_batch1_us"].append(round(bench_inference(args, 5000, r), 2))
        res["loads"].append({"rep": r, "load_before": la0, "load_after": loadavg()})
        log("rep", r, {k: v[-1] for k, v in res.items() if k != "loads"})
    summary = {}
    for k in ("env_only_random_steps_per_s", "updates_only_per_s", "loop_env_steps_per_s",
              "inference_batch1_us"):
        v = res[k]
        summary[k] = {"median": statistics.median(v), "min": min(v), "max": max(v), "reps": v}
    summary["loop_gradient_updates_per_s"] = dict(summary["loop_env_steps_per_s"])
    summary["note"] = "UTD=1: in the whole loop gradient updates/s == env steps/s"
    summary["loads"] = res["loads"]
    return summary


def train(args):
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    env = PointTargetEnv()
    env.action_space.seed(args.seed)
    agent = SAC(args)
    buf = Replay(args.buffer, args.seed)
    o, _ = env.reset(seed=args.seed)
    curve = []
    train_finals = []
    solved = None
    t_start = time.perf_counter()
    eval_time = 0.0
    stats = (0.0, 0.0, 1.0, math.log(N_ACT))
    last_t, last_step = t_start, 0
    for step in range(1, args.max_steps + 1):
        if step <= args.learning_starts:
            a = env.action_space.sample()
        else:
            a = agent.act(o)
        no, r, term, trunc, info = env.step(a)
        buf.add(o, a, r, no, float(term))
        if term or trunc:
            train_finals.append(info["dist"])
            o, _ = env.reset()
        else:
            o = no
        if step > args.learning_starts:
            stats = agent.update(buf.sample(args.batch))
        if step % 100 == 0 and time.perf_counter() - t_start > args.wall_cap:
            break  # hard wall-clock cap (checked every 100 steps)
        if step % args.eval_every == 0:
            e0 = time.perf_counter()
            ev = evaluate(agent, args.eval_episodes, 10_000 + step)
            e1 = time.perf_counter()
            eval_time += e1 - e0
            wall = e1 - t_start
            rate = (step - last_step) / (e0 - last_t)
            last_t, last_step = e1, step
            pt = {"step": step, "wall_s": round(wall, 1), "eval_final_dist": round(ev, 4),
                  "train_final_dist_last20": round(float(np.mean(train_finals[-20:])), 4),
                  "alpha": round(stats[2], 4), "entropy": round(stats[3], 3),
                  "q_loss": round(stats[0], 4), "sps_since_last": round(rate, 1),
                  "load": loadavg()}
            curve.append(pt)
            log(pt)
            if solved is None and ev < args.threshold:
                solved = {"env_steps": step, "wall_s": round(wall, 1),
                          "wall_s_excl_eval": round(wall - eval_time, 1)}
                if args.stop_when_solved:
                    break
            if wall > args.wall_cap:
                break
    total = time.perf_counter() - t_start
    return {"solved": solved, "threshold": args.threshold, "total_steps": step,
            "total_wall_s": round(total, 1), "eval_wall_s": round(eval_time, 1),
            "mean_train_sps_excl_eval": round(step / (total - eval_time), 1), "curve": curve}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", choices=["throughput", "train"], default="throughput")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--tau", type=float, default=0.005)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--buffer", type=int, default=1_000_000)
    ap.add_argument("--learning-starts", type=int, default=1000)
    ap.add_argument("--target-entropy-scale", type=float, default=0.89)
    # throughput mode
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--env-steps", type=int, default=50_000)
    ap.add_argument("--updates", type=int, default=2000)
    ap.add_argument("--loop-steps", type=int, default=2000)
    # train mode
    ap.add_argument("--max-steps", type=int, default=2_000_000)
    ap.add_argument("--wall-cap", type=float, default=600.0)
    ap.add_argument("--eval-every", type=int, default=2500)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--threshold", type=float, default=0.05)
    ap.add_argument("--stop-when-solved", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    out = {"bench": "sac_discrete", "mode": args.mode,
           "config": {k: v for k, v in vars(args).items()},
           "torch_threads": torch.get_num_threads(),
           "versions": {"torch": torch.__version__, "numpy": np.__version__,
                        "gymnasium": gym.__version__},
           "python": platform.python_version()}
    if args.mode == "throughput":
        out["throughput"] = throughput(args)
    else:
        out["train"] = train(args)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
