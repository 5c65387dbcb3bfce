#!/usr/bin/env python3
"""The policy study's driver: `buoy train` for every variant in configs/ and every seed, then one
table per variant of the held-out figures (mean ± sd over seeds).

  python3 docs/experiments/policy-study/study.py run [--jobs 2] [--seeds 1,2,3] [VARIANT ...]
  python3 docs/experiments/policy-study/study.py table [VARIANT ...]

Each variant is configs/<name>.toml, merged over the default preset (`buoy train --config`).
Runs go to runs/policy-study/<variant>/s<seed>/ (summary.json there); a finished run is not run
again. With --jobs 2 two runs share the two cores: updates and environment steps are tied by the
replay's rate limiter, so errors and updates to target are unaffected, but wall-clock times are
not comparable; time to target is measured with --jobs 1.
"""
import argparse
import concurrent.futures as cf
import json
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", "..", ".."))
BUOY = os.environ.get("BUOY", os.path.join(ROOT, "target", "release", "buoy"))
RUNS = os.environ.get("BUOY_STUDY_RUNS", os.path.join(ROOT, "runs", "policy-study"))


def variants(names):
    found = sorted(f[:-5] for f in os.listdir(os.path.join(HERE, "configs")) if f.endswith(".toml"))
    return names or found


def run_one(variant, seed, extra):
    out = os.path.join(RUNS, variant, f"s{seed}")
    summary = os.path.join(out, "summary.json")
    if os.path.exists(summary):
        return variant, seed, "reused"
    os.makedirs(os.path.dirname(out), exist_ok=True)
    cmd = [BUOY, "train", "--seed", str(seed), "--run-dir", out,
           "--config", os.path.join(HERE, "configs", f"{variant}.toml"), "--json", *extra]
    with open(out + ".log", "w") as log:
        res = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=log, text=True)
    if res.returncode != 0:
        return variant, seed, f"exit {res.returncode} (see {out}.log)"
    with open(summary, "w") as f:
        f.write(res.stdout)
    return variant, seed, "done"


def load(variant, seed):
    path = os.path.join(RUNS, variant, f"s{seed}", "summary.json")
    with open(path) as f:
        return json.load(f)


def pm(xs, digits=4):
    xs = [x for x in xs if x is not None]
    if not xs:
        return "—"
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{statistics.mean(xs):.{digits}f} ± {sd:.{digits}f}"


def table(names, seeds):
    print("| variant | seeds | selected path1 | selected path2 | final path1 | final path2 "
          "| validation | updates to target | time to target (s) | wall (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    rows = {}
    for v in variants(names):
        got = []
        for s in seeds:
            try:
                got.append(load(v, s))
            except (OSError, json.JSONDecodeError):
                pass
        if not got:
            continue
        col = lambda f: [f(x) for x in got]
        rows[v] = got
        print(f"| {v} | {len(got)} | {pm(col(lambda x: x['path1_error']))} "
              f"| {pm(col(lambda x: x['path2_error']))} "
              f"| {pm(col(lambda x: x['final_eval']['path1_error']))} "
              f"| {pm(col(lambda x: x['final_eval']['path2_error']))} "
              f"| {pm(col(lambda x: x['validation_error']))} "
              f"| {pm(col(lambda x: x.get('updates_to_target')), 0)} "
              f"| {pm(col(lambda x: x.get('time_to_target_s')), 1)} "
              f"| {pm(col(lambda x: x['wall_s']), 1)} |")
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["run", "table"])
    ap.add_argument("variants", nargs="*")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--train-args", default="", help="more `buoy train` flags, one string")
    args = ap.parse_intermixed_args()
    extra = args.train_args.split()
    seeds = [int(s) for s in args.seeds.split(",")]
    if args.what == "run":
        jobs = [(v, s) for v in variants(args.variants) for s in seeds]
        with cf.ThreadPoolExecutor(args.jobs) as pool:
            for v, s, status in pool.map(lambda j: run_one(*j, extra), jobs):
                print(f"{v} seed {s}: {status}", file=sys.stderr, flush=True)
    table(args.variants, seeds)


if __name__ == "__main__":
    main()
