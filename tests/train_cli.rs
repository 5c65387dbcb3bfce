//! `buoy train`, `buoy eval` and `--resume` as a user runs them, with networks small enough
//! to train for a few hundred updates in seconds.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn buoy(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_buoy"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the buoy binary runs")
}

fn stdout_json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().expect("a line")).expect("the last line is JSON")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("buoy-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

const TINY: &str = r#"
[sac]
hidden = [16, 16]
batch_size = 16
lr = 1e-3

[train]
envs_per_actor = 2
learning_starts = 100
updates_per_step = 0.5

[learner]
eval_every = 100
checkpoint_every = 100
log_every = 50

[learner.eval]
episodes = 1
"#;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// A PNG's width and height and how many distinct colours it holds.
fn png_size_and_colours(path: &Path) -> ((u32, u32), usize) {
    let file = std::fs::File::open(path).expect("a figure");
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a frame");
    let px = info.color_type.samples();
    let colours: std::collections::HashSet<&[u8]> =
        buf[..info.buffer_size()].chunks_exact(px).collect();
    ((info.width, info.height), colours.len())
}

/// The stderr of a tiny run (its progress lines) into `run`.
fn train_stderr(cfg: &Path, run: &Path) -> Vec<u8> {
    let out = buoy(&[
        "train",
        "--config",
        s(cfg),
        "--steps",
        "1200",
        "--run-dir",
        s(run),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stderr
}

#[test]
fn train_writes_a_run_folder_that_eval_and_resume_continue_from() {
    let dir = temp_dir("run");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    let run = dir.join("run");
    let first = stdout_json(&buoy(&[
        "train",
        "--config",
        s(&cfg),
        "--steps",
        "1200",
        "--run-dir",
        s(&run),
        "--json",
    ]));
    for key in [
        "path1_error",
        "path2_error",
        "env1_settled_error",
        "env2_settled_error",
        "env2_hit_rate",
        "env_steps",
        "updates",
        "wall_s",
        "policy_version",
    ] {
        assert!(!first[key].is_null(), "summary lacks {key}: {first}");
    }
    assert!(
        first["env_steps"].as_u64().expect("steps") >= 1200,
        "{first}"
    );
    let updates = first["updates"].as_u64().expect("updates");
    let version = first["policy_version"].as_u64().expect("version");
    assert!(updates > 0 && version > 1, "{first}");
    assert_eq!(first["actors"].as_array().map(Vec::len), Some(2), "{first}");
    // The replay's account of loss is in the summary: one shard, never killed, its ring not
    // full, so nothing lost.
    assert_eq!(
        first["replay_losses"],
        serde_json::json!([{"shard": 0, "lost_at_restore": 0, "replaced_while_checkpointing": 0}]),
        "{first}"
    );
    for f in [
        "summary.json",
        "config.toml",
        "metrics.csv",
        "checkpoints/latest",
        "checkpoints/best/policy.safetensors",
    ] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    // The run keeps its log lines at info, whatever RUST_LOG showed on stderr (warn here).
    let log = std::fs::read_to_string(run.join("train.log")).expect("train.log");
    assert!(
        log.contains(" INFO ") && log.contains("learner finished"),
        "{log}"
    );
    let events = std::fs::read_dir(&run)
        .expect("ls")
        .filter_map(|e| e.ok())
        .any(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with("events.out.tfevents.")
        });
    assert!(events, "no TensorBoard event file");
    let saved: Value =
        serde_json::from_slice(&std::fs::read(run.join("summary.json")).expect("read"))
            .expect("json");
    assert_eq!(saved["updates"], first["updates"]);

    // The run's figures are named in the summary and are real pictures: each a PNG of the
    // chart's size with more colours than a blank chart's background, grid and text.
    let plots: Vec<String> = first["plots"]
        .as_array()
        .expect("plots")
        .iter()
        .map(|p| p.as_str().expect("a path").to_string())
        .collect();
    let names: Vec<&str> = plots
        .iter()
        .map(|p| p.rsplit('/').next().unwrap_or(p))
        .collect();
    assert_eq!(
        names,
        [
            "path1.png",
            "path2.png",
            "errors.png",
            "actions.png",
            "learning.png",
            "return.png",
            "alpha.png"
        ],
        "{first}"
    );
    for p in &plots {
        let (size, colours) = png_size_and_colours(Path::new(p));
        assert_eq!(size, (800, 480), "{p}");
        assert!(colours >= 6, "{p}: {colours} colours");
    }
    // Progress went to stderr as plain lines (not a terminal), numbers rounded, no NaN.
    let stderr = String::from_utf8_lossy(&train_stderr(&cfg, &dir.join("progress"))).into_owned();
    assert!(stderr.contains("/1200 steps ("), "{stderr}");
    assert!(stderr.contains("steps/s |"), "{stderr}");
    assert!(!stderr.contains("NaN"), "{stderr}");

    // The evaluation is deterministic: eval of the run's best policy reproduces the summary.
    let eval = stdout_json(&buoy(&["eval", "--checkpoint", s(&run), "--json"]));
    assert_eq!(eval["path1_error"], first["path1_error"], "{eval}");
    assert_eq!(eval["path2_error"], first["path2_error"], "{eval}");

    // The best policy is the one with the lowest validation error (seeded Env1/Env2 episodes)
    // over every evaluation; the paths are not used to choose.
    assert_eq!(first["selected_on"], "validation", "{first}");
    let validation = |r: &Value| {
        let t = |m: &str| r[m]["tracking_error"].as_f64().expect("tracking error");
        t("env1").max(t("env2"))
    };
    let lowest = std::fs::read_dir(run.join("eval"))
        .expect("eval folder")
        .filter_map(|e| e.ok())
        .map(|e| {
            let v: Value =
                serde_json::from_slice(&std::fs::read(e.path()).expect("read")).expect("eval json");
            validation(&v["report"])
        })
        .fold(f64::INFINITY, f64::min);
    assert_eq!(first["validation_error"].as_f64(), Some(lowest), "{first}");
    assert_eq!(validation(&eval), lowest, "{eval}");

    // The same policy under a current: the JSON names it, and the figures change.
    let current = dir.join("current.toml");
    std::fs::write(
        &current,
        "[env.disturbance]\ncurrent_speed = 0.3\ncurrent_heading = 1.5707963\n",
    )
    .expect("write");
    let under = stdout_json(&buoy(&[
        "eval",
        "--checkpoint",
        s(&run),
        "--config",
        s(&current),
        "--json",
    ]));
    assert_eq!(under["disturbance"]["current_speed"], 0.3, "{under}");
    assert_eq!(eval["disturbance"]["current_speed"], 0.0, "{eval}");
    assert_ne!(under["path1_error"], eval["path1_error"], "{under}");
    // What the policy sees cannot change.
    std::fs::write(&current, "[env]\nobs_include_streak = true\n").expect("write");
    let out = buoy(&["eval", "--checkpoint", s(&run), "--config", s(&current)]);
    assert_eq!(out.status.code(), Some(64), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot change"));

    // The policy's rollouts become a dataset; replaying its actions reproduces every row.
    let data = dir.join("data");
    let collected = buoy(&[
        "collect",
        "--checkpoint",
        s(&run),
        "--episodes",
        "3",
        "--out",
        s(&data),
        "--json",
    ]);
    let c = stdout_json(&collected);
    assert_eq!(c["sources"]["env2"]["rows"], 3 * 101, "{c}");
    // Its progress, in plain lines where stderr is not a terminal: the last says all is done.
    let progress = String::from_utf8_lossy(&collected.stderr);
    assert!(
        progress.contains("8/8 episodes (100%), 0 s left") && !progress.contains("NaN"),
        "{progress}"
    );
    let p1 = buoy_dataset::Rollouts::read(&data.join("path1.safetensors")).expect("path1");
    assert_eq!(p1.rows(), 101);
    assert_eq!(p1.meta.source, "path1");
    // The run's actions: the default preset's seventeen.
    let space: buoy_sim::ActionSpace = first["action_space"]
        .as_str()
        .expect("action space")
        .parse()
        .expect("a set");
    let env_cfg = buoy_sim::EnvConfig {
        action_space: space,
        ..buoy_sim::EnvConfig::default()
    };
    let mut env = buoy_sim::Env::new(env_cfg, buoy_sim::Mode::Path1, 0).expect("env");
    for t in 1..p1.rows() {
        let st = env.step(p1.action[t] as u32).expect("step");
        let want: Vec<f32> = st.l().iter().map(|&v| v as f32).collect();
        assert_eq!(p1.lengths(t).to_vec(), want, "row {t}");
    }
    let e1 = buoy_dataset::Rollouts::read(&data.join("env1.safetensors")).expect("env1");
    assert_eq!(e1.episodes().len(), 3);

    // Distil the dataset into a winch model, then drive both paths with policy and winch.
    let winch = dir.join("winch");
    let distilled = buoy(&[
        "distill",
        "--dataset",
        s(&data),
        "--out",
        s(&winch),
        "--epochs",
        "2",
        "--json",
    ]);
    let d = stdout_json(&distilled);
    assert_eq!(d["epochs"], 2, "{d}");
    // A line per epoch with its losses, the second at the whole budget.
    let progress = String::from_utf8_lossy(&distilled.stderr);
    let epochs: Vec<&str> = progress
        .lines()
        .filter(|l| l.contains("validation loss"))
        .collect();
    assert_eq!(epochs.len(), 2, "a line per epoch: {progress}");
    assert!(
        epochs[1].contains("windows (100%)") && epochs[1].contains("epoch 2"),
        "{progress}"
    );
    assert!(
        d["heldout"]["path1"]["transitions"].as_u64() == Some(100),
        "{d}"
    );
    assert!(winch.join("plots/loss.png").is_file());
    let plots = dir.join("figures");
    let ev = stdout_json(&buoy(&[
        "eval",
        "--checkpoint",
        s(&run),
        "--winch",
        s(&winch),
        "--plots",
        s(&plots),
        "--json",
    ]));
    let paths = ev["collaborative"]["paths"].as_array().expect("paths");
    // path1, path2, then the seeded Env1 and Env2 episodes (one each here: --episodes 1).
    let names: Vec<_> = paths
        .iter()
        .map(|p| p["path"].as_str().unwrap_or(""))
        .collect();
    assert_eq!(names, ["path1", "path2", "env1", "env2"], "{ev}");
    for p in paths {
        // Every controller on its own reel.
        let loops = p["closed_loop"].as_array().expect("closed_loop");
        let who: Vec<_> = loops
            .iter()
            .map(|c| c["controller"].as_str().unwrap_or(""))
            .collect();
        assert_eq!(
            who,
            [
                "persistence",
                "linear",
                "transformer",
                "tension",
                "feedforward",
                "predictive",
                "oracle"
            ]
        );
        for c in loops {
            let travel = c["reel_travel"].as_f64().expect("travel");
            let peak = c["peak_tension"].as_f64().expect("peak");
            assert!(
                travel.is_finite() && travel > 0.0 && peak.is_finite(),
                "{c}"
            );
        }
    }
    // The tension controllers' gains were tuned (on training episodes) and are reported with
    // the model's horizon.
    let collab = &ev["collaborative"];
    assert!(
        collab["gains"]["tension"]["kp"]
            .as_f64()
            .is_some_and(|k| k > 0.0),
        "{collab}"
    );
    assert_eq!(collab["horizon"], 5, "{collab}");
    for (p, name) in paths.iter().zip(["path1", "path2"]) {
        assert_eq!(p["path"], name);
        assert_eq!(p["steps"], 100);
        // The same drive as the plain evaluation.
        assert_eq!(p["tracking_error"], ev[format!("{name}_error")], "{ev}");
        for who in ["winch", "persistence", "linear"] {
            let e = &p[who]["l_ab"];
            let (mean, max) = (
                e["mean"].as_f64().expect("mean"),
                e["max"].as_f64().expect("max"),
            );
            assert!(mean.is_finite() && mean > 0.0 && max >= mean, "{who}: {p}");
        }
        for f in ["tracking", "lengths", "tension", "payout"] {
            assert!(
                plots.join(format!("{name}_{f}.png")).is_file(),
                "{name}_{f}.png"
            );
        }
    }
    assert!(plots.join("loss.png").is_file());
    std::fs::write(winch.join("model.safetensors"), b"garbage").expect("corrupt");
    let out = buoy(&["eval", "--checkpoint", s(&run), "--winch", s(&winch)]);
    assert_eq!(
        out.status.code(),
        Some(64),
        "a corrupt winch model is a usage error"
    );

    // Resume continues the counters and the policy versions.
    let second = stdout_json(&buoy(&[
        "train",
        "--resume",
        s(&run),
        "--steps",
        "2000",
        "--json",
    ]));
    assert!(second["updates"].as_u64().expect("u") > updates, "{second}");
    assert!(
        second["policy_version"].as_u64().expect("v") > version,
        "{second}"
    );
    assert!(second["env_steps"].as_u64().expect("s") >= 2000, "{second}");

    // A corrupted checkpoint is refused with the file named, exit code 64.
    let latest = std::fs::read_to_string(run.join("checkpoints/latest")).expect("latest");
    let ckpt = run.join("checkpoints").join(latest.trim());
    std::fs::write(ckpt.join("policy.safetensors"), b"not weights").expect("corrupt");
    let out = buoy(&["eval", "--checkpoint", s(&ckpt)]);
    assert_eq!(out.status.code(), Some(64));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("policy.safetensors is corrupt"), "{err}");
    // Resuming that checkpoint by name is refused the same way; resuming the run passes over
    // it to the newest good one, saying which and why.
    let out = buoy(&["train", "--resume", s(&ckpt), "--steps", "3000"]);
    assert_eq!(
        out.status.code(),
        Some(64),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = buoy(&["train", "--resume", s(&run), "--steps", "3000"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("passed over") && err.contains(latest.trim()) && err.contains("is corrupt"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A finer discrete set end to end: `buoy train --action-space discrete17` trains through the
/// real replay server, learner and actors; its checkpoint carries the 17-way head, and `buoy
/// eval` reads the set back from the run and reproduces the summary's figures.
#[test]
fn weights_published_as_f16_are_adopted_by_every_actor() {
    let dir = temp_dir("f16");
    let cfg = dir.join("f16.toml");
    let f16 = TINY.replace("[learner]\n", "[learner]\npublish_dtype = \"f16\"\n");
    assert_ne!(f16, TINY);
    std::fs::write(&cfg, f16).expect("config");
    let run = dir.join("run");
    let summary = stdout_json(&buoy(&[
        "train",
        "--config",
        s(&cfg),
        "--steps",
        "1200",
        "--deterministic",
        "--run-dir",
        s(&run),
        "--json",
    ]));
    let actors = summary["actors"].as_array().expect("actors");
    assert!(!actors.is_empty(), "{summary}");
    for a in actors {
        // In lockstep the actor adopts every update's f16 weights, decoded to f32.
        assert!(a["policy_updates"].as_u64().expect("adopted") >= 2, "{a}");
        assert!(a["policy_version"].as_u64().expect("version") >= 2, "{a}");
    }
    // What is kept is the learner's own f32 policy.
    let weights = std::fs::read(run.join("checkpoints/best/policy.safetensors")).expect("best");
    let header = String::from_utf8_lossy(&weights[..weights.len().min(4096)]).into_owned();
    assert!(
        header.contains("\"F32\"") && !header.contains("\"F16\""),
        "{header}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_finer_discrete_set_trains_through_the_service_and_evaluates() {
    let dir = temp_dir("discrete17");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    let run = dir.join("run");
    let summary = stdout_json(&buoy(&[
        "train",
        "--config",
        s(&cfg),
        "--action-space",
        "discrete17",
        "--steps",
        "1200",
        "--run-dir",
        s(&run),
        "--json",
    ]));
    assert_eq!(summary["action_space"], "discrete17", "{summary}");
    assert!(
        summary["updates"].as_u64().expect("updates") > 0,
        "{summary}"
    );
    let weights = std::fs::read(run.join("checkpoints/best/policy.safetensors")).expect("best");
    let header = String::from_utf8_lossy(&weights[..weights.len().min(4096)]).into_owned();
    assert!(header.contains("categorical:17"), "head: {header}");
    let figures = dir.join("figures");
    let eval = stdout_json(&buoy(&[
        "eval",
        "--checkpoint",
        s(&run.join("checkpoints/best")),
        "--plots",
        s(&figures),
        "--beside",
        "mpc17",
        "--json",
    ]));
    assert_eq!(eval["path1_error"], summary["path1_error"], "{eval}");
    assert_eq!(eval["path2_error"], summary["path2_error"], "{eval}");
    // `--beside`: each path's steps split into approach, turns and steady for the policy and
    // the planner; the split covers every step and averages back to the tracking error.
    let rows = eval["where_the_error_is"].as_array().expect("rows");
    let who: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| {
            (
                r["path"].as_str().expect("path"),
                r["who"].as_str().expect("who"),
            )
        })
        .collect();
    assert_eq!(
        who,
        [
            ("path1", "policy"),
            ("path1", "mpc17-h2"),
            ("path2", "policy"),
            ("path2", "mpc17-h2")
        ],
        "{eval}"
    );
    assert_eq!(rows[0]["tracking_error"], eval["path1_error"], "{eval}");
    for r in rows {
        let part = |k: &str| {
            let (n, e) = (
                r[k]["steps"].as_u64().expect("steps"),
                r[k]["error"].as_f64().expect("error"),
            );
            (n, n as f64 * e)
        };
        let parts = ["approach", "turns", "steady"].map(part);
        assert_eq!(parts.iter().map(|p| p.0).sum::<u64>(), 100, "{r}");
        assert_eq!(parts[0].0, 20, "{r}");
        let mean = parts.iter().map(|p| p.1).sum::<f64>() / 100.0;
        let all = r["tracking_error"].as_f64().expect("error");
        assert!((mean - all).abs() < 1e-12, "{r}");
    }
    // path1 turns every ten steps; path2's circle never turns.
    assert!(rows[0]["turns"]["steps"].as_u64() >= Some(20), "{eval}");
    assert_eq!(rows[2]["turns"]["steps"], 0, "{eval}");
    // `--plots` draws an old run's figures, the learning curve from the run's metrics.csv.
    assert_eq!(eval["plots"].as_array().map(Vec::len), Some(7), "{eval}");
    let (size, colours) = png_size_and_colours(&figures.join("learning.png"));
    assert!(size == (800, 480) && colours >= 6, "{size:?} {colours}");
    let resumed = buoy(&[
        "train",
        "--resume",
        s(&run),
        "--action-space",
        "discrete",
        "--steps",
        "2400",
    ]);
    assert!(!resumed.status.success(), "resumed over another set");
    assert!(
        String::from_utf8_lossy(&resumed.stderr)
            .contains("cannot resume a run trained over discrete17"),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_training_config_exits_64_before_anything_starts() {
    let dir = temp_dir("bad");
    let cfg = dir.join("bad.toml");
    // `buoy train` over a config file of `text`, into the folder `run`.
    let train = |text: &str| {
        std::fs::write(&cfg, text).expect("config");
        buoy(&[
            "train",
            "--config",
            s(&cfg),
            "--run-dir",
            s(&dir.join("run")),
        ])
    };
    let out = train("[sac]\ngamma = 1.5\n");
    assert_eq!(out.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&out.stderr).contains("gamma"));
    assert!(
        !dir.join("run").exists(),
        "nothing is created for a bad config"
    );
    std::fs::write(&cfg, "[learner]\nno_such_field = 1\n").expect("config");
    let out = buoy(&["train", "--config", s(&cfg)]);
    assert_eq!(out.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no_such_field"));
    // buoy train sets the replay's rate limiter from [train]; one of the file's own would be
    // ignored, so it is refused with the keys that do set it.
    let out = train(
        "[replay.rate_limiter]\nmin_size = 1000\nsamples_per_insert = 8.0\nerror_buffer = 2000.0\n",
    );
    assert_eq!(out.status.code(), Some(64));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("replay.rate_limiter") && err.contains("updates_per_step"),
        "{err}"
    );
    assert!(!dir.join("run").exists());
    let out = buoy(&["eval", "--checkpoint", s(&dir)]);
    assert_eq!(out.status.code(), Some(64));
    let _ = std::fs::remove_dir_all(&dir);
}

/// What two runs of a seed must agree on: every figure but the wall-clock ones and the paths
/// the run folders differ in.
fn figures(summary: &Value) -> Value {
    let mut v = summary.clone();
    if let Some(m) = v.as_object_mut() {
        for k in [
            "wall_s",
            "time_to_target_s",
            "updates_per_s",
            "env_steps_per_s",
            "run_dir",
            "best_policy",
            "checkpoint",
            "actors",
            "plots",
        ] {
            m.remove(k);
        }
    }
    v
}

/// `metrics.csv` without its wall-clock column and the timing scalars (`perf/*`).
fn metric_values(run: &Path) -> Vec<(String, String, String)> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).expect("metrics.csv");
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.len() == 4 && !f[2].starts_with("perf/"))
                .then(|| (f[0].to_string(), f[2].to_string(), f[3].to_string()))
        })
        .collect()
}

#[test]
fn two_deterministic_runs_of_a_seed_give_the_same_figures() {
    let dir = temp_dir("deterministic");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    // The same budget as the config's one key instead of the flag.
    let budgeted = dir.join("budget.toml");
    let text = TINY.replace("[learner]\n", "[learner]\nmax_env_steps = 1600\n");
    std::fs::write(&budgeted, text).expect("config");
    let run = |name: &str, seed: &str, budget: &[&str]| {
        let run = dir.join(name);
        let mut args = vec![
            "train",
            "--deterministic",
            "--seed",
            seed,
            "--run-dir",
            s(&run),
        ];
        args.extend_from_slice(budget);
        args.push("--json");
        let summary = stdout_json(&buoy(&args));
        (summary, metric_values(&run))
    };
    let flag = ["--config", s(&cfg), "--steps", "1600"];
    let (a, ma) = run("a", "7", &flag);
    let (b, mb) = run("b", "7", &flag);
    assert_eq!(figures(&a), figures(&b));
    assert!(ma.len() > 50, "{} scalars", ma.len());
    assert_eq!(ma, mb, "metrics.csv, wall-clock aside");
    // (1600 − 100 learning starts) · 0.5 updates per step, exactly.
    assert_eq!(a["updates"], 750);
    let (c, _) = run("c", "8", &["--config", s(&budgeted)]);
    assert_ne!(figures(&a), figures(&c), "another seed, another run");
    assert_eq!(
        (c["updates"].clone(), c["env_steps"].clone()),
        (a["updates"].clone(), a["env_steps"].clone()),
        "[learner] max_env_steps is the budget --steps sets"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_short_deterministic_run_learns_to_track_better_than_the_greedy_controller() {
    let dir = temp_dir("learns");
    let cfg = dir.join("learn.toml");
    std::fs::write(
        &cfg,
        "[learner]\neval_every = 500\ncheckpoint_every = 100000\n",
    )
    .expect("config");
    let greedy = stdout_json(&buoy(&[
        "sim",
        "rollout",
        "--env",
        "path1",
        "--controller",
        "greedy",
        "--json",
    ]))["tracking_error"]
        .as_f64()
        .expect("greedy's error");
    let summary = stdout_json(&buoy(&[
        "train",
        "--preset",
        "continuous",
        "--config",
        s(&cfg),
        "--deterministic",
        "--seed",
        "3",
        "--steps",
        "40000",
        "--run-dir",
        s(&dir.join("run")),
        "--json",
    ]));
    let path1 = summary["path1_error"].as_f64().expect("path1");
    // 2375 updates of the continuous preset: the policy chosen on the validation episodes tracks
    // the held-out path1 better than the coast-predicting controller over the paper's actions
    // (0.0259; seeds 1–3 gave 0.014–0.015 here).
    // The discrete default's policies sit at 0.019–0.025 after as many updates, too close to
    // it for a test that must not depend on the machine's rounding.
    assert!(path1 < greedy, "selected policy {path1}, greedy {greedy}");
    assert!(
        path1 < 0.9 * greedy,
        "selected policy {path1}, greedy {greedy}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `buoy train --deterministic` over `discrete17` for 1600 steps with `config`, in `dir/name`:
/// its summary and run folder.
fn lockstep_run_over_17(dir: &Path, name: &str, config: &str) -> (Value, PathBuf) {
    let cfg = dir.join(format!("{name}.toml"));
    std::fs::write(&cfg, config).expect("config");
    let run = dir.join(name);
    let summary = stdout_json(&buoy(&[
        "train",
        "--deterministic",
        "--config",
        s(&cfg),
        "--action-space",
        "discrete17",
        "--steps",
        "1600",
        "--run-dir",
        s(&run),
        "--json",
    ]));
    (summary, run)
}

/// Demonstrations: with `[actor] teacher = "mpc17"` in all of an actor's environments, the
/// episodes the actor reports are the planner's, through the real replay, learner and actor:
/// far closer to the robot than the same run's without a teacher (random actions, then an
/// untrained policy).
#[test]
fn a_teacher_acts_in_its_environments_and_its_episodes_reach_the_learner() {
    let dir = temp_dir("teacher");
    let mean_train_error = |name: &str, extra: &str| {
        // In lockstep every episode is reported before the updates it precedes: the rows
        // do not depend on how fast the learner runs.
        let config = format!("{TINY}\n[actor]\nreport_every_ms = 20\n{extra}");
        let (summary, run) = lockstep_run_over_17(&dir, name, &config);
        assert!(
            summary["updates"].as_u64().expect("updates") > 0,
            "{summary}"
        );
        let errors: Vec<f64> = metric_values(&run)
            .into_iter()
            .filter(|(_, tag, _)| tag == "train/tracking_error")
            .map(|(_, _, v)| v.parse().expect("a number"))
            .collect();
        assert!(!errors.is_empty(), "{name}: episodes reported");
        errors.iter().sum::<f64>() / errors.len() as f64
    };
    let taught = mean_train_error("taught", "teacher = \"mpc17\"\nteacher_lanes = 2\n");
    let plain = mean_train_error("plain", "");
    eprintln!(
        "training episodes' mean tracking error: {taught:.4} with the teacher, {plain:.4} without"
    );
    assert!(
        taught < 0.5 * plain,
        "the teacher's episodes track the robot: {taught} vs {plain} without"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Behaviour cloning: with `[sac] bc_teacher = "mpc17"` the actor is also cloned towards the
/// planner's action in every sampled state, through the real replay, learner and actor. A
/// short deterministic run then tracks the held-out paths far better than the same run by SAC
/// alone, which has not learned to track yet.
#[test]
fn cloning_the_planner_teaches_a_short_run_to_track() {
    let dir = temp_dir("cloning");
    let path_errors = |name: &str, extra: &str| {
        let config = TINY.replace("[sac]\n", &format!("[sac]\n{extra}"));
        let (summary, _) = lockstep_run_over_17(&dir, name, &config);
        let e = |k: &str| summary[k].as_f64().expect("an error");
        (e("path1_error"), e("path2_error"))
    };
    let taught = path_errors("taught", "bc_teacher = \"mpc17\"\nbc_weight = 5.0\n");
    let plain = path_errors("plain", "");
    eprintln!("path errors after 1600 steps: {taught:?} cloning mpc17, {plain:?} without");
    assert!(
        taught.0 < 0.5 * plain.0 && taught.1 < 0.5 * plain.1,
        "{taught:?} vs {plain:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
