"""A Python actor for a running buoy cluster: it follows the learner's policy, steps a
``BuoyVectorEnv`` with it (actions drawn from the policy's softmax), streams the transitions to
a replay shard and reports its steps and episodes to the learner, as ``buoy actor`` does.

    buoy cluster local --actors 1            # prints every URL; its learner writes DIR/learner/
    python python_actor.py --replay http://127.0.0.1:PORT --learner http://127.0.0.1:PORT \\
        --config DIR/learner/config.toml [--envs 64] [--steps 20000] [--token-file F]

The environment is built from the learner's own ``config.toml`` (its ``[env]``), so the policy
inputs have the length the learner trains on; a replay shard that stores another length is
refused before anything is sent.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

import buoy
from buoy.services import PolicyClient, ReplayClient, Transitions


def run(replay: str, learner: str, config: str | None, envs: int = 64, steps: int = 2000,
        actor_id: int = 1000, seed: int = 0, insert_rows: int = 256, token_file: str | None = None,
        tls_ca: str | None = None, log=print) -> dict:
    """Acts for `steps` vector steps (or until the learner asks actors to stop); returns what
    it did: rows inserted and acknowledged, episodes, the policy versions it acted with."""
    vec = buoy.BuoyVectorEnv(envs, env="env2", config=config, seed=seed)
    dim = vec.single_observation_space.shape[0]
    rng = np.random.default_rng(seed)
    with ReplayClient(replay, token_file=token_file, tls_ca=tls_ca) as rc, \
            PolicyClient(learner, token_file=token_file, tls_ca=tls_ca) as pc:
        info = rc.info()
        if info.obs_dim != dim:
            raise SystemExit(f"the replay stores {info.obs_dim}-value inputs, this environment "
                             f"makes {dim}: pass the learner's config (--config)")
        policy = pc.get(min_version=1, timeout_ms=10_000)
        if policy.obs_dim != dim:
            raise SystemExit(f"the policy takes {policy.obs_dim} inputs, this environment makes {dim}")
        obs, _ = vec.reset(seed=seed)
        pending: list[Transitions] = []
        out = {"inserted": 0, "acked": 0, "episodes": 0, "env_steps": 0,
               "versions": [policy.version], "stopped_by_learner": False}
        reported_steps, episode_errors = 0, [[] for _ in range(envs)]
        finished = []
        for t in range(steps):
            actions = policy.act(obs, greedy=False, rng=rng)
            next_obs, rewards, term, trunc, step_info = vec.step(actions)
            ended = term | trunc
            final = next_obs.copy()
            for i in np.flatnonzero(ended):
                final[i] = step_info["final_obs"][i]
            pending.append(Transitions(obs=obs, action=actions.astype(np.uint32),
                                       reward=rewards.astype(np.float32), next_obs=final,
                                       terminated=term, truncated=trunc))
            for i, e in enumerate(step_info["tracking_error"]):
                episode_errors[i].append(float(e))
            for i in np.flatnonzero(ended):
                errs = episode_errors[i]
                finished.append({"policy_version": policy.version, "steps": len(errs),
                                 "tracking_error": float(np.mean(errs))})
                episode_errors[i] = []
            obs = next_obs
            out["env_steps"] += envs
            if sum(len(p) for p in pending) >= insert_rows or t + 1 == steps:
                acks = rc.insert(pending, policy_version=policy.version, actor_id=actor_id)
                out["inserted"] += sum(len(p) for p in pending)
                out["acked"] += sum(a.items for a in acks)
                pending = []
                ack = pc.report(actor_id, out["env_steps"] - reported_steps, policy.version,
                                episodes=finished)
                out["episodes"] += len(finished)
                reported_steps, finished = out["env_steps"], []
                newer = pc.get()
                if newer.version > policy.version:
                    policy = newer
                    out["versions"].append(policy.version)
                if ack.stop:
                    out["stopped_by_learner"] = True
                    break
        log(f"python actor {actor_id}: {out['acked']} rows acknowledged, {out['episodes']} "
            f"episodes, policy versions {out['versions'][0]}..{out['versions'][-1]}")
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--replay", required=True)
    ap.add_argument("--learner", required=True)
    ap.add_argument("--config", help="the learner's config.toml (its [env] builds the environment)")
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--actor-id", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--token-file")
    ap.add_argument("--tls-ca")
    args = ap.parse_args()
    t0 = time.perf_counter()
    out = run(args.replay, args.learner, args.config, args.envs, args.steps, args.actor_id,
              args.seed, token_file=args.token_file, tls_ca=args.tls_ca,
              log=lambda m: print(m, file=sys.stderr))
    out["wall_s"] = round(time.perf_counter() - t0, 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
