//! `report.md`: the setup, the claims, then one section per experiment with its figures and
//! tables.

use std::fmt::Write as _;

use buoy_sim::controllers::ControllerKind;

use super::plan::{PI1, PI2};
use super::results::{Claim, DistillView, Results, TrackingRow, Verdict};

fn img(s: &mut String, file: &str, alt: &str) {
    let _ = writeln!(s, "![{alt}]({file})\n");
}

/// The title and the time the experiment took.
fn header(s: &mut String, r: &Results, wall_s: f64) {
    let p = &r.plan;
    let _ = writeln!(
        s,
        "# The paper's experiments — `{}` budget\n\n\
         Reproduces section 5 of \"Buoy and Winch Collaborative Control System Based on Deep \
         Reinforcement Learning\" (J. Mar. Sci. Eng. 2025, 13(2), 326) with this system. \
         Written by `buoy experiment paper --budget {}` on {} cores.\n",
        p.budget,
        p.budget,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    let total: f64 = r.stage_seconds.values().sum();
    let train: f64 = r
        .stage_seconds
        .iter()
        .filter(|(k, _)| k.starts_with("train "))
        .map(|(_, v)| v)
        .sum();
    let _ = writeln!(
        s,
        "Time: this invocation took {:.1} min. The stages' own wall times add up to {:.1} min \
         — {:.1} min for the {} training runs (and a continuous π₂ per seed), {:.1} min for the \
         winch and the analysis — over \
         every invocation that worked on this folder; training runs that ran side by side \
         (`--jobs`) are each counted in full.\n",
        wall_s / 60.0,
        total / 60.0,
        train / 60.0,
        r.runs.len(),
        (total - train) / 60.0,
    );
}

/// Setup: budget, seeds, training settings.
fn setup(s: &mut String, r: &Results) {
    let plan = &r.plan;
    let p = &r.plan;
    let t = &r.training;
    let _ = writeln!(s, "## Setup\n");
    let _ = writeln!(s, "| | |\n| --- | --- |");
    let _ = writeln!(
        s,
        "| training runs | {} (μ ∈ {{{}}} × Env1, Env2 × seeds {:?}) |",
        r.runs.len(),
        p.mus
            .iter()
            .map(|m| m.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        p.seeds
    );
    let _ = writeln!(
        s,
        "| and beside them | a continuous π₂ per seed ({} μ = {}, the `continuous` preset's changes: continuous SAC, γ 0.95, the evaluated policy averaged), in the tracking section only |",
        PI2.0.to_uppercase(),
        PI2.1
    );
    let _ = writeln!(s, "| environment steps per run | {} |", p.steps);
    let _ = writeln!(
        s,
        "| reward | r_base + r^B + r_rope (Eqs. 2–5); bonus streak {} |",
        match t.bonus_cap {
            Some(c) => format!(
                "capped at μ·min(n, {c}) (the `{}` preset; the paper's bonus is uncapped)",
                p.preset
            ),
            None => format!("uncapped, as in the paper (the `{}` preset)", p.preset),
        }
    );
    let _ = writeln!(
        s,
        "| discrete SAC | hidden {:?}, lr {}, {} updates per env step, greedy evaluation every {} updates |",
        t.hidden, t.lr, t.updates_per_step, t.eval_every
    );
    let _ = writeln!(
        s,
        "| π₁ / π₂ | of the {} μ = {} and {} μ = {} runs, the policy with the lowest validation error (the larger of the seeded Env1 and Env2 episodes' mean tracking errors); path1 and path2 are held out |",
        PI1.0.to_uppercase(),
        PI1.1,
        PI2.0.to_uppercase(),
        PI2.1
    );
    let _ = writeln!(
        s,
        "| winch dataset | π₂'s greedy rollouts: {} Env1 + {} Env2 episodes of 100 steps (seed {}), path1 and path2 held out |",
        p.collect_episodes, p.collect_episodes, plan.seeds[0]
    );
    let _ = writeln!(
        s,
        "| distillation | {} epochs at most{}, early stopping on the validation loss |",
        p.distill_epochs,
        p.windows_per_epoch
            .map_or(String::new(), |n| format!(", {n} windows per epoch"))
    );
    let _ = writeln!(
        s,
        "\nEvery run is seeded (`buoy train --seed`: the networks' initial weights, the \
         environments, exploration and replay sampling), but its actors and learner run \
         asynchronously, so which transitions each update sees depends on timing: a rerun gives \
         figures within the spread between seeds, not the same ones, and a verdict near its \
         threshold can flip. The full config of every run is `train.toml`; each run's folder \
         under `runs/` holds its metrics, evaluations and checkpoints.\n"
    );
}

/// The paper's claims, each with its verdict.
fn claims_section(s: &mut String, r: &Results) {
    claims_table(s, "## The paper's claims at this budget", &r.claims);
}

/// A claims table under `heading`, numbered, with its verdicts and how many held.
pub(crate) fn claims_table(s: &mut String, heading: &str, claims: &[Claim]) {
    let _ = writeln!(s, "{heading}\n");
    let _ = writeln!(
        s,
        "| | section | claim | measured | verdict |\n| --- | --- | --- | --- | --- |"
    );
    for (i, c) in claims.iter().enumerate() {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | **{}** |",
            i + 1,
            c.source,
            c.claim,
            c.measured,
            c.verdict.label()
        );
    }
    let held = claims.iter().filter(|c| c.verdict == Verdict::Held).count();
    let _ = writeln!(s, "\n{held} of {} held.\n", claims.len());
}

/// 1. The bonus sweep (Figs. 4–7).
fn sweep_section(s: &mut String, r: &Results) {
    let _ = writeln!(s, "## 1. Bonus sweep (5.1.2, Figs. 4–7)\n");
    let _ = writeln!(
        s,
        "Σ r_base per episode against training, for each μ; training episodes (with exploration) \
         and greedy evaluations on the training environment's seeded episodes. Mean over seeds.\n"
    );
    for env in ["env1", "env2"] {
        img(
            s,
            &format!("figures/sweep_{env}_train.png"),
            &format!("{env} training"),
        );
        img(
            s,
            &format!("figures/sweep_{env}_eval.png"),
            &format!("{env} evaluation"),
        );
    }
    let _ = writeln!(
        s,
        "| env | μ | train Σ r_base, first 10 % | last 10 % | eval Σ r_base, last 30 % | train Σ r^B, last 10 % | Σ r_rope | path1 | path2 |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    for w in &r.sweep {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            w.env,
            w.mu,
            w.train_base_first10.pm(1),
            w.train_base_last10.pm(1),
            w.eval_base_last30.pm(1),
            w.train_bonus_last10.pm(0),
            w.train_rope_last10.pm(2),
            w.path1.pm(4),
            w.path2.pm(4)
        );
    }
    let _ = writeln!(
        s,
        "\nPath errors are each run's selected policy (lowest validation error on the seeded Env1/Env2 episodes; the paths are held out). Per run: `data/sweep_runs.csv`; curves: `data/sweep_curves.csv`.\n"
    );
}

/// 2. The reward components (Figs. 8–11).
fn components_section(s: &mut String, r: &Results) {
    let plan = &r.plan;
    let _ = writeln!(s, "## 2. Reward components (5.1.3, Figs. 8–11)\n");
    let _ = writeln!(
        s,
        "π₁ (Env1, μ = 1) and π₂ (Env2, μ = 5): each part's per-episode sum over training, \
         normalised to [0, 1] over the run, and its interval diagram (box: quartiles, line: \
         median, whiskers: the 1.5 IQR fences) over the whole run and its last 10 %.\n"
    );
    for f in ["pi1", "pi2"] {
        img(
            s,
            &format!("figures/components_{f}.png"),
            &format!("{f} components"),
        );
        img(
            s,
            &format!("figures/components_box_{f}.png"),
            &format!("{f} intervals"),
        );
    }
    let _ = writeln!(
        s,
        "| policy | part | raw Σ per episode, last 10 % | median, first 10 % → whole → last 10 % | IQR, whole → last 10 % |\n| --- | --- | --- | --- | --- |"
    );
    for c in &r.components {
        for q in &c.parts {
            let _ = writeln!(
                s,
                "| {} | {} | {:.2} | {:.2} → {:.2} | {:.2} → {:.2} |",
                c.policy,
                q.name,
                q.raw_last10,
                q.median_whole,
                q.median_last10,
                q.iqr_whole,
                q.iqr_last10
            );
        }
    }
    let _ = writeln!(
        s,
        "\nMeans over seeds; the figures show seed {}. Data: `data/components.csv`.\n",
        plan.seeds[0]
    );
}

/// 3. Tracking (Figs. 12–13).
fn tracking_section(s: &mut String, r: &Results) {
    let plan = &r.plan;
    let _ = writeln!(s, "## 3. Tracking (5.1.4, Figs. 12–13)\n");
    for path in ["path1", "path2"] {
        img(
            s,
            &format!("figures/tracking_{path}_x.png"),
            &format!("{path} x"),
        );
        img(
            s,
            &format!("figures/tracking_{path}_y.png"),
            &format!("{path} y"),
        );
    }
    let _ = writeln!(
        s,
        "| controller | path1 | path2 | per seed (path1; path2) |\n| --- | --- | --- | --- |"
    );
    let scripted = super::analysis::SCRIPTED.map(ControllerKind::name);
    for c in ["π₁", "π₂", "continuous π₂"].into_iter().chain(scripted) {
        let (a, b) = (r.track("path1", c), r.track("path2", c));
        let f = |t: Option<&TrackingRow>| t.map_or("–".into(), |t| t.error.pm(4));
        let seeds = |t: Option<&TrackingRow>| {
            t.map_or(String::new(), |t| {
                t.per_seed
                    .iter()
                    .map(|e| format!("{e:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            })
        };
        let name = match c.parse::<ControllerKind>() {
            Ok(kind) => kind.describe(kind.default_horizon()),
            Err(_) if c == "continuous π₂" => {
                "continuous π₂ (Env2, μ = 5, any push on the unit disc)".into()
            }
            Err(_) => c.to_string(),
        };
        let _ = writeln!(
            s,
            "| {name} | {} | {} | {}; {} |",
            f(a),
            f(b),
            seeds(a),
            seeds(b)
        );
    }
    let _ = writeln!(
        s,
        "\nMean horizontal buoy–robot distance over the 100 steps. The figures show seed {}'s policies. Data: `data/tracking.csv`. \
         The continuous π₂ and CEM go beyond the paper (its future work): the same reward and training, the buoy acting with \
         any push on the unit disc (`docs/experiments/continuous/report.md`); CEM is the strongest scripted controller over \
         that disc, as MPC is over the five actions.\n",
        plan.seeds[0]
    );
    let _ = writeln!(
        s,
        "π₁ and π₂ are each run's selected policy, chosen on the seeded Env1/Env2 episodes \
         (validation), never on these paths, so these are held-out figures. Each run's last \
         policy, for comparison:\n"
    );
    let _ = writeln!(s, "| policy | path1 | path2 |\n| --- | --- | --- |");
    for (name, (env, mu)) in [("π₁ (last)", PI1), ("π₂ (last)", PI2)] {
        if let Some(w) = r.sweep_row(env, mu) {
            let _ = writeln!(
                s,
                "| {name} | {} | {} |",
                w.final_path1.pm(4),
                w.final_path2.pm(4)
            );
        }
    }
    let _ = writeln!(s);
}

/// 4. The winch (Fig. 14).
fn winch_section(s: &mut String, r: &Results) {
    let _ = writeln!(s, "## 4. The winch (5.2, Fig. 14)\n");
    let rows: Vec<String> = r
        .winch
        .rows
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    let d = &r.winch.distill;
    let _ = writeln!(
        s,
        "Dataset (transitions per source): {}. Distillation: {} epochs, best epoch {}, {:.0} s.\n",
        rows.join(", "),
        d.epochs,
        d.best_epoch,
        d.wall_s
    );
    img(s, "figures/winch_loss.png", "winch loss");
    winch_predictions(s, d);
    winch_collab(s, r);
}

/// The model's predictions on every split, one step and several steps ahead.
fn winch_predictions(s: &mut String, d: &DistillView) {
    let _ = writeln!(
        s,
        "| split | transitions | raw MSE of l_(t+1): transformer | persistence | linear | standardised-Δl MSE: transformer | persistence | linear |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut splits = vec![
        ("train".to_string(), d.train.clone()),
        ("validation".to_string(), d.val.clone()),
    ];
    splits.extend(
        d.heldout
            .iter()
            .map(|(k, v)| (format!("{k} (held out)"), v.clone())),
    );
    for (k, v) in &splits {
        let _ = writeln!(
            s,
            "| {k} | {} | {:.2e} | {:.2e} | {:.2e} | {:.3} | {:.3} | {:.3} |",
            v.transitions,
            v.raw_mse,
            v.persistence_raw_mse,
            v.linear_raw_mse,
            v.dl_mse,
            v.persistence_dl_mse,
            v.linear_dl_mse
        );
    }
    if splits.iter().any(|(_, v)| v.ahead.len() > 1) {
        let _ = writeln!(
            s,
            "\n**Steps ahead** — standardised MSE of the change l_(t+k) − l_t, transformer / linear \
             extrapolation / persistence:\n"
        );
        let h = splits.iter().map(|(_, v)| v.ahead.len()).max().unwrap_or(0);
        let head: Vec<String> = (1..=h).map(|k| format!("k = {k}")).collect();
        let _ = writeln!(
            s,
            "| split | {} |\n| --- |{}",
            head.join(" | "),
            " --- |".repeat(h)
        );
        for (k, v) in &splits {
            let cells: Vec<String> = v
                .ahead
                .iter()
                .map(|a| {
                    format!(
                        "{:.3} / {:.3} / {:.3}",
                        a.dl_mse, a.linear_dl_mse, a.persistence_dl_mse
                    )
                })
                .collect();
            let _ = writeln!(s, "| {k} | {} |", cells.join(" | "));
        }
    }
}

/// The collaborative run and the closed loop, in still water and under the current.
fn winch_collab(s: &mut String, r: &Results) {
    let _ = writeln!(
        s,
        "\n**Collaborative run** — π₂ drives the buoy while the transformer, fed the last 50 steps, \
         predicts the next lengths; |predicted − actual| mean / max:\n"
    );
    let _ = writeln!(
        s,
        "| path | tracking error | predictor | L_AB | L_BC(A) | L_BC(L) |\n| --- | --- | --- | --- | --- | --- |"
    );
    for c in &r.winch.collab {
        for (name, e) in [
            ("transformer", &c.winch),
            ("persistence", &c.persistence),
            ("linear", &c.linear),
        ] {
            let _ = writeln!(
                s,
                "| {} | {:.4} | {name} | {:.1e} / {:.1e} | {:.1e} / {:.1e} | {:.1e} / {:.1e} |",
                c.path,
                c.tracking_error,
                e.l_ab.mean,
                e.l_ab.max,
                e.l_bc_a.mean,
                e.l_bc_a.max,
                e.l_bc_l.mean,
                e.l_bc_l.max
            );
        }
    }
    let _ = writeln!(
        s,
        "\n**Closed loop** — each winch controller commands the reel's line speed through its \
         drive (a first-order lag within speed and torque limits, `docs/reel.md`): the reactive \
         ones (persistence, linear, the PI on tension and feed-forward + PI, both with gains \
         tuned on training episodes), the transformer's next step, the predictive controller \
         planning over the transformer's horizon, and the oracle planning over the true spans; \
         cable tension is the largest segment's, the band's edge and the slack allowance are \
         `[env.reel]`'s; reel travel is per episode:\n"
    );
    closed_loop_table(s, &r.winch.collab);
    let _ = writeln!(
        s,
        "\n**Closed loop under a {} units/s current** (flowing east, on the buoy, the robot's \
         surroundings and the cables: `[env.disturbance]`, `winch/current.toml`), the same \
         policy, model and controllers, all of them trained or tuned in still water:\n",
        r.winch.current_speed
    );
    closed_loop_table(s, &r.winch.collab_current);
    let _ = writeln!(s);
    for path in ["path1", "path2"] {
        for (kind, what) in [
            ("lengths", "lengths"),
            ("tension", "tension per controller"),
            ("payout", "paid-out against needed length"),
        ] {
            let f = format!("figures/winch/{path}_{kind}.png");
            if r.figures.contains(&f) {
                img(s, &f, &format!("{path} {what}"));
            }
        }
    }
}

/// One closed-loop table: every controller on every path and seeded mode.
fn closed_loop_table(s: &mut String, collab: &[buoy_winch::collab::CollabPath]) {
    let _ = writeln!(
        s,
        "| path | episodes | controller | peak tension | mean tension | above band | slack beyond | reel travel |\n| --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    for c in collab {
        for k in &c.closed_loop {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.3} | {:.3} | {:.1}% | {:.1}% | {:.3} |",
                c.path,
                c.episodes,
                k.controller,
                k.peak_tension,
                k.mean_tension,
                100.0 * k.above_band,
                100.0 * k.slack_beyond,
                k.reel_travel
            );
        }
    }
}

/// The files written.
fn files_section(s: &mut String, r: &Results) {
    let _ = writeln!(s, "## Files\n");
    let _ = writeln!(
        s,
        "- `results.json`: every table and claim above\n\
         - `data/`: the numbers behind each figure (`sweep_runs.csv`, `sweep_curves.csv`, `components.csv`, `tracking.csv`, `winch_loss.csv`)\n\
         - `figures/`: {} PNGs\n\
         - `runs/<env>-mu<μ>-s<seed>/`: each training run (metrics.csv, TensorBoard events, eval/, checkpoints/)\n\
         - `winch/`: dataset/, model/ (the distilled transformer), collab.json, collab-current.json (under the current of current.toml)\n\
         - `logs/`: every stage's output",
        r.figures.len()
    );
}

/// `report.md`: every section in order (`wall_s`: this invocation's time).
pub fn markdown(r: &Results, wall_s: f64) -> String {
    let mut s = String::new();
    header(&mut s, r, wall_s);
    setup(&mut s, r);
    claims_section(&mut s, r);
    sweep_section(&mut s, r);
    components_section(&mut s, r);
    tracking_section(&mut s, r);
    winch_section(&mut s, r);
    files_section(&mut s, r);
    s
}
