"""Steps per second of the Python package against its baselines, side by side in one run;
prints ONE JSON line.

- ``buoy.BuoyEnv.step`` from Python (env2, random actions, resets included), bare and through
  ``gymnasium.make`` (the checker and order wrappers Gymnasium adds);
- ``buoy.BuoyVectorEnv.step`` at N = 1024 (one thread), all of Python's cost included (the
  actions array in, the arrays and the info dict out);
- the NumPy reference (``bench/python/buoy_env_ref.py``): scalar and batched at N = 1024;
- ``buoy bench sim --envs 1024 --threads 1`` (the Rust VecEnv alone), when ``$BUOY`` or
  target/release/buoy exists.

Each figure is the median of 3 repetitions. Actions are drawn before the clock starts.

Run: python bench_python_env.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import gymnasium
import numpy as np

import buoy

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench" / "python"))
import buoy_env_ref as ref  # noqa: E402

REPS = 3


def median_rate(run) -> float:
    return statistics.median(run(rep) for rep in range(REPS))


def python_scalar(steps: int, make: bool) -> float:
    def run(rep):
        env = gymnasium.make("buoy/Buoy-v0", env="env2") if make else buoy.BuoyEnv("env2")
        env.reset(seed=rep)
        actions = np.random.default_rng(rep).integers(0, 5, steps).tolist()
        t0 = time.perf_counter()
        for a in actions:
            _, _, _, truncated, _ = env.step(a)
            if truncated:
                env.reset()
        return steps / (time.perf_counter() - t0)

    return median_rate(run)


def python_vector(n: int, steps: int, threads: int) -> float:
    def run(rep):
        env = buoy.BuoyVectorEnv(n, env="env2", seed=rep, threads=threads)
        env.reset(seed=rep)
        actions = np.random.default_rng(rep).integers(0, 5, (steps, n))
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        return n * steps / (time.perf_counter() - t0)

    return median_rate(run)


def numpy_scalar(steps: int) -> float:
    def run(rep):
        env = ref.BuoyEnv("env2", seed=rep)
        env.reset()
        actions = np.random.default_rng(rep).integers(0, 5, steps).tolist()
        t0 = time.perf_counter()
        for a in actions:
            if env.t >= 100:
                env.reset()
            env.step(a)
        return steps / (time.perf_counter() - t0)

    return median_rate(run)


def numpy_batch(n: int, steps: int) -> float:
    def run(rep):
        env = ref.BuoyEnvBatch(n, "env2", seed=rep, autoreset=True)
        env.reset()
        actions = np.random.default_rng(rep).integers(0, 5, (steps, n))
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        return n * steps / (time.perf_counter() - t0)

    return median_rate(run)


def rust_vec(n: int) -> float | None:
    exe = os.environ.get("BUOY") or str(ROOT / "target" / "release" / "buoy")
    if not Path(exe).is_file():
        return None
    out = subprocess.run(
        [exe, "bench", "sim", "--envs", str(n), "--threads", "1", "--env", "env2", "--json"],
        check=True, stdout=subprocess.PIPE, text=True,
    ).stdout
    doc = json.loads(out.strip().splitlines()[-1])
    for key in ("steps_per_s_vec",):
        if key in doc:
            return float(doc[key])
    return None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    k = 10 if args.quick else 1
    n = 1024
    res = {
        "python_scalar_steps_per_s": python_scalar(200_000 // k, make=False),
        "python_scalar_make_steps_per_s": python_scalar(100_000 // k, make=True),
        "python_vec1024_steps_per_s": python_vector(n, 2000 // k, threads=1),
        "python_vec1024_2threads_steps_per_s": python_vector(n, 2000 // k, threads=2),
        "numpy_scalar_steps_per_s": numpy_scalar(20_000 // k),
        "numpy_batch1024_steps_per_s": numpy_batch(n, 200 // k),
        "rust_vec1024_steps_per_s": rust_vec(n),
        "load_average_1m": os.getloadavg()[0],
    }
    res["vec_over_numpy_batch"] = res["python_vec1024_steps_per_s"] / res["numpy_batch1024_steps_per_s"]
    if res["rust_vec1024_steps_per_s"]:
        res["vec_over_rust_vec"] = res["python_vec1024_steps_per_s"] / res["rust_vec1024_steps_per_s"]
    print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in res.items()}))


if __name__ == "__main__":
    main()
