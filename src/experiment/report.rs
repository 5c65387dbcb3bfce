//! The paper's claims checked against the results, and `report.md`.

use std::fmt::Write as _;

use serde::Serialize;

use super::analysis::{Results, Stat, SweepRow, TrackingRow};
use super::{PI1, PI2};

/// What a run says about a claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The measurement agrees.
    Held,
    /// It disagrees.
    NotHeld,
    /// The run has no data for it.
    NotMeasured,
}

impl Verdict {
    /// As the report prints it.
    pub fn label(self) -> &'static str {
        match self {
            Self::Held => "held",
            Self::NotHeld => "not held",
            Self::NotMeasured => "not measured",
        }
    }

    fn of(ok: Option<bool>) -> Self {
        match ok {
            Some(true) => Self::Held,
            Some(false) => Self::NotHeld,
            None => Self::NotMeasured,
        }
    }
}

/// One claim of the paper beside this run's numbers.
#[derive(Clone, Debug, Serialize)]
pub struct Claim {
    /// Short id.
    pub id: &'static str,
    /// The paper's section (or "this project" for a stricter check of our own).
    pub source: &'static str,
    /// The claim.
    pub claim: String,
    /// What was measured, with the numbers.
    pub measured: String,
    /// Held / not held / not measured.
    pub verdict: Verdict,
}

fn pm(s: &Stat, digits: usize) -> String {
    if !s.mean.is_finite() {
        return "–".into();
    }
    if s.n > 1 {
        format!("{:.digits$} ± {:.digits$}", s.mean, s.sd)
    } else {
        format!("{:.digits$}", s.mean)
    }
}

fn finite(xs: &[f64]) -> Option<()> {
    xs.iter().all(|x| x.is_finite()).then_some(())
}

fn row<'a>(r: &'a Results, env: &str, mu: f64) -> Option<&'a SweepRow> {
    r.sweep.iter().find(|s| s.env == env && s.mu == mu)
}

fn track<'a>(r: &'a Results, path: &str, controller: &str) -> Option<&'a TrackingRow> {
    r.tracking
        .iter()
        .find(|t| t.path == path && t.controller == controller)
}

/// The sweep claim for `env`: `best_mu` should have the highest evaluation Σ r_base.
fn mu_claim(r: &Results, env: &str, best_mu: f64) -> (String, Option<bool>) {
    let rows: Vec<&SweepRow> = r.sweep.iter().filter(|s| s.env == env).collect();
    let measured = rows
        .iter()
        .map(|s| {
            format!(
                "μ {}: {} (path1 {})",
                s.mu,
                pm(&s.eval_base_last30, 1),
                pm(&s.path1, 3)
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let vals: Vec<f64> = rows.iter().map(|s| s.eval_base_last30.mean).collect();
    let ok = finite(&vals).and_then(|_| {
        let best = rows
            .iter()
            .max_by(|a, b| a.eval_base_last30.mean.total_cmp(&b.eval_base_last30.mean))?;
        Some(best.mu == best_mu)
    });
    (
        format!(
            "evaluation Σ r_base per episode (last 30 % of evaluations, mean ± sd over seeds) — {measured}"
        ),
        ok,
    )
}

/// The claims, checked.
pub fn claims(r: &Results) -> Vec<Claim> {
    let mut out = Vec::new();
    let short = if r.plan.steps < 1_000_000 {
        format!(
            " At {} env steps per run, shorter than the paper's training.",
            r.plan.steps
        )
    } else {
        String::new()
    };
    let (m, ok) = mu_claim(r, "env1", 1.0);
    let spread = match (row(r, "env1", 1.0), row(r, "env1", 5.0)) {
        (Some(a), Some(b)) if a.eval_base_last30.n > 1 => {
            let gap = a.eval_base_last30.mean - b.eval_base_last30.mean;
            if gap.abs() < a.eval_base_last30.sd + b.eval_base_last30.sd {
                " The μ 1 – μ 5 gap is within the seeds' spread."
            } else {
                " The μ 1 – μ 5 gap exceeds the seeds' spread."
            }
        }
        _ => " One seed: no spread.",
    };
    out.push(Claim {
        id: "mu-env1",
        source: "5.1.2",
        claim: "A higher bonus weight μ degrades π₁ in Env1 after long training: μ = 1 gives the best basic reward (the paper's π₁).".into(),
        measured: format!("{m}.{spread}{short}"),
        verdict: Verdict::of(ok),
    });
    let (m, ok) = mu_claim(r, "env2", 5.0);
    out.push(Claim {
        id: "mu-env2",
        source: "5.1.2",
        claim: "In Env2, where the bonus is elusive, a large μ pays off: μ = 5 gives the best basic reward (the paper's π₂).".into(),
        measured: format!("{m}.{short}"),
        verdict: Verdict::of(ok),
    });

    let mut rise = Vec::new();
    let mut narrow = Vec::new();
    let mut rise_ok = Some(true);
    let mut narrow_ok = Some(true);
    for c in &r.components {
        for p in &c.parts {
            if !(p.iqr_whole.is_finite() && p.iqr_last10.is_finite()) {
                narrow_ok = None;
                rise_ok = None;
                continue;
            }
            narrow.push(format!(
                "{} {}: IQR {:.2} → {:.2}",
                c.policy, p.name, p.iqr_whole, p.iqr_last10
            ));
            narrow_ok = narrow_ok.map(|b| b && p.iqr_last10 < p.iqr_whole);
            if p.name != "r_rope" {
                rise.push(format!(
                    "{} {}: median {:.2} → {:.2}",
                    c.policy, p.name, p.median_first10, p.median_last10
                ));
                rise_ok = rise_ok.map(|b| b && p.median_last10 > p.median_first10);
            }
        }
    }
    if r.components.is_empty() {
        rise_ok = None;
        narrow_ok = None;
    }
    out.push(Claim {
        id: "parts-rise",
        source: "5.1.3, Fig. 8",
        claim: "Over training the basic reward and the bonus rise (normalised r_base and r^B are higher in the last 10 % of training than in the first 10 %).".into(),
        measured: format!("normalised, first 10 % → last 10 %: {}", rise.join("; ")),
        verdict: Verdict::of(rise_ok),
    });
    out.push(Claim {
        id: "parts-settle",
        source: "5.1.3, Figs. 9–11",
        claim: "The reward parts settle: over the last 10 % of training each lies in a narrower interval than over the whole run.".into(),
        measured: format!("normalised, whole run → last 10 %: {}", narrow.join("; ")),
        verdict: Verdict::of(narrow_ok),
    });

    let paths = ["path1", "path2"];
    let mut all = Vec::new();
    let mut below = Some(true);
    for policy in ["π₁", "π₂"] {
        for path in paths {
            match track(r, path, policy) {
                Some(t) if t.error.mean.is_finite() => {
                    all.push(format!("{policy} {path} {}", pm(&t.error, 4)));
                    below = below.map(|b| b && t.per_seed.iter().all(|&e| e < 0.05));
                }
                _ => below = None,
            }
        }
    }
    out.push(Claim {
        id: "track-005",
        source: "5.1.4",
        claim: "π₁ and π₂ both track path1 and path2 with a mean error below 0.05.".into(),
        measured: format!(
            "best policy of every seed, mean ± sd: {} (held only if every seed is below)",
            all.join("; ")
        ),
        verdict: Verdict::of(below),
    });
    let (p1, p2) = (track(r, "path1", "π₁"), track(r, "path1", "π₂"));
    let (m, ok) = match (p1, p2) {
        (Some(a), Some(b)) if a.error.mean.is_finite() && b.error.mean.is_finite() => (
            format!("path1: π₂ {} vs π₁ {}", pm(&b.error, 4), pm(&a.error, 4)),
            Some(b.error.mean < a.error.mean),
        ),
        _ => ("no path1 runs".into(), None),
    };
    out.push(Claim {
        id: "pi2-path1",
        source: "5.1.4",
        claim: "π₂ tracks better than π₁ on path1, the fast-changing target.".into(),
        measured: m,
        verdict: Verdict::of(ok),
    });

    let d = &r.winch.distill;
    let mut raws = vec![("validation".to_string(), d.val)];
    raws.extend(d.heldout.iter().map(|(k, v)| (k.clone(), *v)));
    let raw_text = raws
        .iter()
        .map(|(k, s)| {
            format!(
                "{k} {:.1e} (persistence {:.1e})",
                s.raw_mse, s.persistence_raw_mse
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let raw_ok = finite(&raws.iter().map(|(_, s)| s.raw_mse).collect::<Vec<_>>())
        .map(|_| raws.iter().all(|(_, s)| s.raw_mse < 0.03));
    out.push(Claim {
        id: "winch-003",
        source: "5.2",
        claim: "The winch transformer predicts the next cable lengths with an error below 0.03.".into(),
        measured: format!("raw MSE of l_(t+1): {raw_text}. Persistence meets this bound too, so it says little on its own"),
        verdict: Verdict::of(raw_ok),
    });
    let held: Vec<(&String, &buoy_winch::Scores)> = d.heldout.iter().collect();
    let dl_text = held
        .iter()
        .map(|(k, s)| {
            format!(
                "{k} {:.3} (persistence {:.3}, linear {:.3})",
                s.dl_mse, s.persistence_dl_mse, s.linear_dl_mse
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let dl_ok =
        (!held.is_empty()).then(|| held.iter().all(|(_, s)| s.dl_mse < s.persistence_dl_mse));
    out.push(Claim {
        id: "winch-beats-persistence",
        source: "this project",
        claim: "(A stricter test than the paper's.) On the held-out paths the transformer's standardised Δl error is below persistence.".into(),
        measured: format!("standardised-Δl MSE: {dl_text}"),
        verdict: Verdict::of(dl_ok),
    });
    let c = &r.winch.collab;
    let c_text = c
        .iter()
        .map(|p| {
            format!(
                "{} tracking {:.4}, L_AB |error| {:.1e} (persistence {:.1e})",
                p.path, p.tracking_error, p.winch.l_ab.mean, p.persistence.l_ab.mean
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let c_ok = (!c.is_empty()).then(|| c.iter().all(|p| p.tracking_error < 0.05));
    out.push(Claim {
        id: "collab",
        source: "5.2",
        claim: "Together, the buoy policy (π₂) and the winch model keep the tracking error below 0.05 on both paths while the winch sets the cable lengths.".into(),
        measured: c_text,
        verdict: Verdict::of(c_ok),
    });
    out
}

fn img(s: &mut String, file: &str, alt: &str) {
    let _ = writeln!(s, "![{alt}]({file})\n");
}

/// `report.md`.
pub fn markdown(r: &Results, wall_s: f64) -> String {
    let plan = &r.plan;
    let mut s = String::new();
    let p = &r.plan;
    let t = &r.training;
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
         — {:.1} min for the {} training runs, {:.1} min for the winch and the analysis — over \
         every invocation that worked on this folder; training runs that ran side by side \
         (`--jobs`) are each counted in full.\n",
        wall_s / 60.0,
        total / 60.0,
        train / 60.0,
        r.runs.len(),
        (total - train) / 60.0,
    );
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
    let _ = writeln!(s, "| environment steps per run | {} |", p.steps);
    let _ = writeln!(
        s,
        "| reward | r_base + r^B + r_rope (Eqs. 2–5); bonus streak {} |",
        match t.bonus_cap {
            Some(c) => format!(
                "capped at μ·min(n, {c}) (the `default` preset; the paper's bonus is uncapped)"
            ),
            None => "uncapped, as in the paper".into(),
        }
    );
    let _ = writeln!(
        s,
        "| discrete SAC | hidden {:?}, lr {}, {} updates per env step, greedy evaluation every {} updates |",
        t.hidden, t.lr, t.updates_per_step, t.eval_every
    );
    let _ = writeln!(
        s,
        "| π₁ / π₂ | the best policy (path errors) of the {} μ = {} and {} μ = {} runs |",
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
        "\nThe learner's initial weights are not seeded (candle's CPU device has no seed), so a \
         rerun differs from this one within the spread between seeds. The full config of every \
         run is `train.toml`; each run's folder under `runs/` holds its metrics, evaluations and \
         checkpoints.\n"
    );

    let _ = writeln!(s, "## The paper's claims at this budget\n");
    let _ = writeln!(
        s,
        "| | section | claim | measured | verdict |\n| --- | --- | --- | --- | --- |"
    );
    for (i, c) in r.claims.iter().enumerate() {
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
    let held = r
        .claims
        .iter()
        .filter(|c| c.verdict == Verdict::Held)
        .count();
    let _ = writeln!(s, "\n{held} of {} held.\n", r.claims.len());

    let _ = writeln!(s, "## 1. Bonus sweep (5.1.2, Figs. 4–7)\n");
    let _ = writeln!(
        s,
        "Σ r_base per episode against training, for each μ; training episodes (with exploration) \
         and greedy evaluations on the training environment's seeded episodes. Mean over seeds.\n"
    );
    for env in ["env1", "env2"] {
        img(
            &mut s,
            &format!("figures/sweep_{env}_train.png"),
            &format!("{env} training"),
        );
        img(
            &mut s,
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
            pm(&w.train_base_first10, 1),
            pm(&w.train_base_last10, 1),
            pm(&w.eval_base_last30, 1),
            pm(&w.train_bonus_last10, 0),
            pm(&w.train_rope_last10, 2),
            pm(&w.path1, 4),
            pm(&w.path2, 4)
        );
    }
    let _ = writeln!(
        s,
        "\nPath errors are each run's best policy (by its evaluations). Per run: `data/sweep_runs.csv`; curves: `data/sweep_curves.csv`.\n"
    );

    let _ = writeln!(s, "## 2. Reward components (5.1.3, Figs. 8–11)\n");
    let _ = writeln!(
        s,
        "π₁ (Env1, μ = 1) and π₂ (Env2, μ = 5): each part's per-episode sum over training, \
         normalised to [0, 1] over the run, and its interval diagram (box: quartiles, line: \
         median, whiskers: the 1.5 IQR fences) over the whole run and its last 10 %.\n"
    );
    for f in ["pi1", "pi2"] {
        img(
            &mut s,
            &format!("figures/components_{f}.png"),
            &format!("{f} components"),
        );
        img(
            &mut s,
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

    let _ = writeln!(s, "## 3. Tracking (5.1.4, Figs. 12–13)\n");
    for path in ["path1", "path2"] {
        img(
            &mut s,
            &format!("figures/tracking_{path}_x.png"),
            &format!("{path} x"),
        );
        img(
            &mut s,
            &format!("figures/tracking_{path}_y.png"),
            &format!("{path} y"),
        );
    }
    let _ = writeln!(
        s,
        "| controller | path1 | path2 | per seed (path1; path2) |\n| --- | --- | --- | --- |"
    );
    for c in ["π₁", "π₂", "mpc", "greedy"] {
        let (a, b) = (track(r, "path1", c), track(r, "path2", c));
        let f = |t: Option<&TrackingRow>| t.map_or("–".into(), |t| pm(&t.error, 4));
        let seeds = |t: Option<&TrackingRow>| {
            t.map_or(String::new(), |t| {
                t.per_seed
                    .iter()
                    .map(|e| format!("{e:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            })
        };
        let name = match c {
            "mpc" => "MPC (scripted, 8-step exhaustive search)",
            "greedy" => "greedy (scripted bang-bang)",
            other => other,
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
        "\nMean horizontal buoy–robot distance over the 100 steps. The figures show seed {}'s policies. Data: `data/tracking.csv`.\n",
        plan.seeds[0]
    );
    let _ = writeln!(
        s,
        "π₁ and π₂ are each run's best policy, which the learner picks by its evaluations on \
         these same two paths, so their errors are optimistic. Each run's last policy, with no \
         such selection:\n"
    );
    let _ = writeln!(s, "| policy | path1 | path2 |\n| --- | --- | --- |");
    for (name, (env, mu)) in [("π₁ (last)", PI1), ("π₂ (last)", PI2)] {
        if let Some(w) = row(r, env, mu) {
            let _ = writeln!(
                s,
                "| {name} | {} | {} |",
                pm(&w.final_path1, 4),
                pm(&w.final_path2, 4)
            );
        }
    }
    let _ = writeln!(s);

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
    img(&mut s, "figures/winch_loss.png", "winch loss");
    let _ = writeln!(
        s,
        "| split | transitions | raw MSE of l_(t+1): transformer | persistence | linear | standardised-Δl MSE: transformer | persistence | linear |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut splits = vec![
        ("train".to_string(), d.train),
        ("validation".to_string(), d.val),
    ];
    splits.extend(
        d.heldout
            .iter()
            .map(|(k, v)| (format!("{k} (held out)"), *v)),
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
                e.l_bc_h.mean,
                e.l_bc_h.max,
                e.l_bc_v.mean,
                e.l_bc_v.max
            );
        }
    }
    let _ = writeln!(s);
    for path in ["path1", "path2"] {
        let f = format!("figures/winch/{path}_lengths.png");
        if r.figures.contains(&f) {
            img(&mut s, &f, &format!("{path} lengths"));
        }
    }
    let _ = writeln!(s, "## Files\n");
    let _ = writeln!(
        s,
        "- `results.json`: every table and claim above\n\
         - `data/`: the numbers behind each figure (`sweep_runs.csv`, `sweep_curves.csv`, `components.csv`, `tracking.csv`, `winch_loss.csv`)\n\
         - `figures/`: {} PNGs\n\
         - `runs/<env>-mu<μ>-s<seed>/`: each training run (metrics.csv, TensorBoard events, eval/, checkpoints/)\n\
         - `winch/`: dataset/, model/ (the distilled transformer), collab.json\n\
         - `logs/`: every stage's output",
        r.figures.len()
    );
    s
}
