//! The paper's claims checked against the results, each held, not held or not measured, with
//! the numbers and the rule stated.

use super::results::{Claim, Results, SweepRow, Verdict};

fn finite(xs: &[f64]) -> Option<()> {
    xs.iter().all(|x| x.is_finite()).then_some(())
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
                s.eval_base_last30.pm(1),
                s.path1.pm(3)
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

/// Claims 1–2: the bonus sweep's best μ in Env1 and Env2.
fn sweep_claims(r: &Results, out: &mut Vec<Claim>) {
    let short = if r.plan.steps < 1_000_000 {
        format!(
            " At {} env steps per run, shorter than the paper's training.",
            r.plan.steps
        )
    } else {
        String::new()
    };
    let (m, ok) = mu_claim(r, "env1", 1.0);
    let spread = match (r.sweep_row("env1", 1.0), r.sweep_row("env1", 5.0)) {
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
}

/// Claims 3–4: the reward parts rise and settle.
fn component_claims(r: &Results, out: &mut Vec<Claim>) {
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
}

/// Claims 5–6: both policies track both paths; π₂ beats π₁ on path1.
fn tracking_claims(r: &Results, out: &mut Vec<Claim>) {
    let paths = ["path1", "path2"];
    let mut all = Vec::new();
    let mut below = Some(true);
    for policy in ["π₁", "π₂"] {
        for path in paths {
            match r.track(path, policy) {
                Some(t) if t.error.mean.is_finite() => {
                    all.push(format!("{policy} {path} {}", t.error.pm(4)));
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
            "selected (validation) policy of every seed, held-out mean ± sd: {} (held only if every seed is below)",
            all.join("; ")
        ),
        verdict: Verdict::of(below),
    });
    let (p1, p2) = (r.track("path1", "π₁"), r.track("path1", "π₂"));
    let (m, ok) = match (p1, p2) {
        (Some(a), Some(b)) if a.error.mean.is_finite() && b.error.mean.is_finite() => (
            format!("path1: π₂ {} vs π₁ {}", b.error.pm(4), a.error.pm(4)),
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
}

/// Claims 7–9: the winch model's error, ours against persistence, the collaborative run.
fn winch_claims(r: &Results, out: &mut Vec<Claim>) {
    let d = &r.winch.distill;
    let mut raws = vec![("validation".to_string(), d.val.clone())];
    raws.extend(d.heldout.iter().map(|(k, v)| (k.clone(), v.clone())));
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
    let c: Vec<_> = r
        .winch
        .collab
        .iter()
        .filter(|p| p.path.starts_with("path"))
        .collect();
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
    out.push(closed_loop_claim(
        &r.winch.collab,
        "winch-closed-loop",
        "Planning the reel's line speed over the winch transformer's predictions keeps the cable inside the safe band (not above the tension limit, not slack beyond the allowance) on more steps than the strongest reactive controller (persistence, linear, the tuned PI, feed-forward + PI), with reel travel no more than its + 10 %.".into(),
    ));
    out.push(closed_loop_claim(
        &r.winch.collab_current,
        "winch-closed-loop-current",
        format!(
            "The same holds under a {} units/s current on the buoy and the cable, with the policy and the winch model trained in still water.",
            r.winch.current_speed
        ),
    ));
}

/// The closed loop: the predictive winch controller, planning over the transformer's
/// predictions, keeps the cable inside the safe band on more steps than the strongest reactive
/// controller (persistence, linear, the tuned PI, feed-forward + PI: the best of them on each
/// path or seeded mode), with reel travel no more than that one's + 10 %.
fn closed_loop_claim(
    collab: &[buoy_winch::collab::CollabPath],
    id: &'static str,
    claim: String,
) -> Claim {
    use buoy_winch::closed_loop::{ControllerScore, WinchController};
    let inside = |c: &ControllerScore| 1.0 - c.above_band - c.slack_beyond;
    let mut text = Vec::new();
    let mut ok = Some(true);
    for p in collab {
        let pick = |name: &str| p.closed_loop.iter().find(|c| c.controller == name);
        let strongest = WinchController::REACTIVE
            .iter()
            .filter_map(|c| pick(c.name()))
            .max_by(|a, b| {
                inside(a)
                    .total_cmp(&inside(b))
                    .then(b.reel_travel.total_cmp(&a.reel_travel))
            });
        match (
            pick(WinchController::Predictive.name()),
            strongest,
            pick(WinchController::Oracle.name()),
        ) {
            (Some(t), Some(r), Some(o)) => {
                text.push(format!(
                    "{}: predictive {:.1}% inside, travel {:.2}; strongest reactive ({}) {:.1}%, {:.2}; oracle {:.1}%",
                    p.path,
                    100.0 * inside(t),
                    t.reel_travel,
                    r.controller,
                    100.0 * inside(r),
                    r.reel_travel,
                    100.0 * inside(o)
                ));
                let held = inside(t) > inside(r) && t.reel_travel <= 1.1 * r.reel_travel;
                ok = ok.map(|o| o && held);
            }
            _ => ok = None,
        }
    }
    if collab.is_empty() {
        ok = None;
    }
    Claim {
        id,
        source: "this project",
        claim,
        measured: text.join("; "),
        verdict: Verdict::of(ok),
    }
}

/// The claims, checked.
pub fn claims(r: &Results) -> Vec<Claim> {
    let mut out = Vec::new();
    sweep_claims(r, &mut out);
    component_claims(r, &mut out);
    tracking_claims(r, &mut out);
    winch_claims(r, &mut out);
    out
}
