#!/usr/bin/env python3
"""The continuous-control study's driver: the bound (every MPC variant on both held-out paths),
then `buoy train` for every variant in configs/ and every seed, one table of the held-out
figures per variant (mean ± sd over seeds).

  python3 docs/experiments/continuous/study.py bound
  python3 docs/experiments/continuous/study.py run [--jobs 1] [--seeds 1,2,3] [VARIANT ...]
  python3 docs/experiments/continuous/study.py table [VARIANT ...]

Each variant is configs/<name>.toml merged over its preset: the first line of the file names it
(`# preset: continuous`; `default` when none), the second says what the variant changes. Runs go
to runs/continuous/<variant>/s<seed>/ (summary.json there); a finished run is not run again.
Time to target is only comparable for runs made one at a time (--jobs 1, the default).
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
RUNS = os.environ.get("BUOY_STUDY_RUNS", os.path.join(ROOT, "runs", "continuous"))


def variants(names):
    found = sorted(f[:-5] for f in os.listdir(os.path.join(HERE, "configs")) if f.endswith(".toml"))
    return names or found


def preset_of(variant):
    with open(os.path.join(HERE, "configs", f"{variant}.toml")) as f:
        first = f.readline().strip()
    return first.split(":", 1)[1].strip() if first.startswith("# preset:") else "default"


def run_one(variant, seed, extra):
    out = os.path.join(RUNS, variant, f"s{seed}")
    summary = os.path.join(out, "summary.json")
    if os.path.exists(summary):
        return variant, seed, "reused"
    os.makedirs(os.path.dirname(out), exist_ok=True)
    cmd = [BUOY, "train", "--seed", str(seed), "--run-dir", out, "--preset", preset_of(variant),
           "--config", os.path.join(HERE, "configs", f"{variant}.toml"), "--json", *extra]
    with open(out + ".log", "w") as log:
        res = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=log, text=True)
    if res.returncode != 0:
        return variant, seed, f"exit {res.returncode} (see {out}.log)"
    with open(summary, "w") as f:
        f.write(res.stdout)
    return variant, seed, "done"


def load(variant, seed):
    with open(os.path.join(RUNS, variant, f"s{seed}", "summary.json")) as f:
        return json.load(f)


def pm(xs, digits=4):
    xs = [x for x in xs if x is not None]
    if not xs:
        return "—"
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{statistics.mean(xs):.{digits}f} ± {sd:.{digits}f}"


def table(names, seeds):
    print("| variant | seeds | path1 | path2 | path1 ‖Δa‖ | path2 ‖Δa‖ | path1 ‖Δv‖ | path2 ‖Δv‖ "
          "| validation | time to target (s) | wall (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for v in variants(names):
        got = []
        for s in seeds:
            try:
                got.append(load(v, s))
            except (OSError, json.JSONDecodeError):
                pass
        if not got:
            continue
        col = lambda key: [x.get(key) for x in got]
        print(f"| {v} | {len(got)} | {pm(col('path1_error'))} | {pm(col('path2_error'))} "
              f"| {pm(col('path1_mean_action_change'), 3)} | {pm(col('path2_mean_action_change'), 3)} "
              f"| {pm(col('path1_mean_speed_change'))} | {pm(col('path2_mean_speed_change'))} "
              f"| {pm(col('validation_error'))} | {pm(col('time_to_target_s'), 1)} "
              f"| {pm(col('wall_s'), 1)} |")


def rollout(controller, path, horizon, space):
    cmd = [BUOY, "sim", "rollout", "--env", path, "--controller", controller,
           "--action-space", space, "--json"]
    if horizon:
        cmd += ["--mpc-horizon", str(horizon)]
    out = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True).stdout
    return json.loads(out)


def bound():
    """Every MPC variant at every horizon on both paths (deterministic: one run each)."""
    print("| controller | actions | horizon | path1 | path2 | path1 ‖Δa‖ | path2 ‖Δa‖ "
          "| path1 ‖Δv‖ | path2 ‖Δv‖ | path1 switches | path2 switches |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    rows = [("greedy", "discrete", [None]), ("greedy", "continuous", [None]),
            ("mpc", "discrete", range(1, 9)), ("mpc9", "continuous", range(1, 6)),
            ("mpc17", "continuous", range(1, 6)), ("mpc33", "continuous", range(1, 5)),
            ("cem", "continuous", range(1, 11))]
    for controller, space, horizons in rows:
        for h in horizons:
            p1, p2 = (rollout(controller, p, h, space) for p in ("path1", "path2"))
            print(f"| {controller} | {space} | {h or '—'} | {p1['tracking_error']:.4f} "
                  f"| {p2['tracking_error']:.4f} | {p1['mean_action_change']:.3f} "
                  f"| {p2['mean_action_change']:.3f} | {p1['mean_speed_change']:.4f} "
                  f"| {p2['mean_speed_change']:.4f} | {100 * p1['action_switch_rate']:.0f} % "
                  f"| {100 * p2['action_switch_rate']:.0f} % |", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["bound", "run", "table"])
    ap.add_argument("variants", nargs="*")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--train-args", default="", help="more `buoy train` flags, one string")
    args = ap.parse_intermixed_args()
    if args.what == "bound":
        bound()
        return
    seeds = [int(s) for s in args.seeds.split(",")]
    if args.what == "run":
        jobs = [(v, s) for v in variants(args.variants) for s in seeds]
        with cf.ThreadPoolExecutor(args.jobs) as pool:
            for v, s, status in pool.map(lambda j: run_one(*j, args.train_args.split()), jobs):
                print(f"{v} seed {s}: {status}", file=sys.stderr, flush=True)
    table(args.variants, seeds)


if __name__ == "__main__":
    main()
