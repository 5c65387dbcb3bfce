//! The robustness experiment's claims, each checked against the scores and marked held / not
//! held / not measured.

use super::grid::{DELAYS, Factor, Group, NOISE, SPEEDS};
use super::results::{Score, SwitchPoint, mean_of};
use crate::paper::results::{Claim, Verdict};

fn or_dash(v: Option<f64>, digits: usize, signed: bool) -> String {
    match v {
        Some(v) if signed => format!("{v:+.digits$}"),
        Some(v) => format!("{v:.digits$}"),
        None => "—".into(),
    }
}

/// Randomisation buys robustness to the largest current.
fn degrades_less(scores: &[Score]) -> Claim {
    let top = SPEEDS[SPEEDS.len() - 1];
    let degradation = |g: Group| {
        Some(mean_of(scores, g, Factor::Current, top)? - mean_of(scores, g, Factor::Still, 0.0)?)
    };
    let (ds, dr) = (
        degradation(Group::StillPi2),
        degradation(Group::RandomisedPi2),
    );
    Claim {
        id: "randomised-degrades-less",
        source: "this project",
        claim: format!(
            "Trained with domain randomisation, π₂ degrades less than when trained in still water at the largest current ({top} units/s, mean over four headings)."
        ),
        measured: format!(
            "rise of the mean tracking error (path1, path2, Env2) from still water: still-water π₂ {}, randomised π₂ {}",
            or_dash(ds, 4, true),
            or_dash(dr, 4, true)
        ),
        verdict: Verdict::of(ds.zip(dr).map(|(s, r)| r < s)),
    }
}

/// The randomised policy against MPC planning in still water, where adapting can help (a
/// current and a delay the policy infers from what its actions did); the other disturbances
/// are reported beside them.
fn beats_mpc(scores: &[Score]) -> Claim {
    let top = SPEEDS[SPEEDS.len() - 1];
    let (delay, noise) = (f64::from(DELAYS[DELAYS.len() - 1]), NOISE[NOISE.len() - 1]);
    let mut parts = Vec::new();
    let mut ok = Some(true);
    for (factor, level, counts) in [
        (Factor::Current, top, true),
        (Factor::Delay, delay, true),
        (Factor::Still, 0.0, false),
        (Factor::Depth, 1.0, false),
        (Factor::Noise, noise, false),
    ] {
        match (
            mean_of(scores, Group::RandomisedPi2, factor, level),
            mean_of(scores, Group::Mpc, factor, level),
        ) {
            (Some(r), Some(m)) => {
                let told = mean_of(scores, Group::MpcTold, factor, level)
                    .map_or(String::new(), |t| format!(", MPC told the current {t:.4}"));
                parts.push(format!("{factor} {level}: {r:.4} vs MPC {m:.4}{told}"));
                if counts {
                    ok = ok.map(|o| o && r < m);
                }
            }
            _ if counts => ok = None,
            _ => {}
        }
    }
    Claim {
        id: "learned-vs-mpc",
        source: "this project",
        claim: format!(
            "Under the largest current ({top} units/s) and the longest delay ({delay} steps), the randomised π₂ tracks better than MPC planning with the still-water model (the other disturbances beside them)."
        ),
        measured: parts.join("; "),
        verdict: Verdict::of(ok),
    }
}

/// Randomisation costs little in still water.
fn keeps_still_water(scores: &[Score]) -> Claim {
    let (s, r) = (
        mean_of(scores, Group::StillPi2, Factor::Still, 0.0),
        mean_of(scores, Group::RandomisedPi2, Factor::Still, 0.0),
    );
    Claim {
        id: "randomised-keeps-still-water",
        source: "this project",
        claim: "Trained on randomised worlds, π₂ is no more than 10 % worse in still water than when trained there.".into(),
        measured: format!(
            "mean tracking error in still water: still-water π₂ {}, randomised π₂ {}",
            or_dash(s, 4, false),
            or_dash(r, 4, false)
        ),
        verdict: Verdict::of(s.zip(r).map(|(s, r)| r <= 1.1 * s)),
    }
}

/// The switching cost smooths the policy at every step.
fn cost_smooths(switching: &[SwitchPoint]) -> Claim {
    let learned: Vec<&SwitchPoint> = switching.iter().filter(|p| p.penalty.is_some()).collect();
    let falls = (learned.len() >= 2).then(|| {
        learned
            .windows(2)
            .all(|w| w[1].switch_rate <= w[0].switch_rate)
    });
    let seeds = learned.iter().map(|p| p.seeds).max().unwrap_or(0);
    let measured: Vec<String> = learned
        .iter()
        .map(|p| {
            format!(
                "cost {}: switch rate {:.3} ± {:.3}, error {:.4} ± {:.4}",
                p.penalty.unwrap_or(0.0),
                p.switch_rate,
                p.switch_rate_sd,
                p.error,
                p.error_sd
            )
        })
        .collect();
    Claim {
        id: "switch-cost-smooths",
        source: "this project",
        claim: format!(
            "The mean switch rate over {seeds} seeds falls at every step of the switching cost (0, 0.5, 2, 8)."
        ),
        measured: measured.join("; "),
        verdict: Verdict::of(falls),
    }
}

/// Continuous actions against the five-action MPC under the largest current: the better of the
/// two continuous policies, with every other controller beside them.
fn continuous_beats_mpc(scores: &[Score]) -> Claim {
    let top = SPEEDS[SPEEDS.len() - 1];
    let at = |g: Group| mean_of(scores, g, Factor::Current, top);
    let best = [Group::ContinuousStillPi2, Group::ContinuousRandomisedPi2]
        .into_iter()
        .filter_map(at)
        .reduce(f64::min);
    let measured: Vec<String> = [
        Group::ContinuousStillPi2,
        Group::ContinuousRandomisedPi2,
        Group::StillPi2,
        Group::RandomisedPi2,
        Group::Mpc,
        Group::Cem,
    ]
    .into_iter()
    .map(|g| format!("{} {}", g.label(), or_dash(at(g), 4, false)))
    .collect();
    Claim {
        id: "continuous-vs-mpc",
        source: "this project",
        claim: format!(
            "Under the largest current ({top} units/s, mean over four headings), a π₂ over continuous actions tracks better than MPC over the five actions planning with the still-water model."
        ),
        measured: format!("current {top}: {}", measured.join(", ")),
        verdict: Verdict::of(best.zip(at(Group::Mpc)).map(|(c, m)| c < m)),
    }
}

/// Every claim, in report order.
pub fn claims(scores: &[Score], switching: &[SwitchPoint]) -> Vec<Claim> {
    vec![
        degrades_less(scores),
        beats_mpc(scores),
        keeps_still_water(scores),
        cost_smooths(switching),
        continuous_beats_mpc(scores),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(controller: Group, factor: Factor, level: f64, error: f64) -> Score {
        Score {
            controller,
            seed: 1,
            factor,
            level,
            heading: 0.0,
            path1: error,
            path2: error,
            env2: error,
            error,
            switch_rate: 0.0,
        }
    }

    fn point(penalty: f64, switch_rate: f64) -> SwitchPoint {
        SwitchPoint {
            switch_rate,
            ..SwitchPoint::learned(penalty, &[(0.05, switch_rate)])
        }
    }

    #[test]
    fn each_claim_is_held_not_held_or_not_measured_by_its_numbers() {
        use Factor::*;
        use Group::*;
        let mut scores = vec![
            score(StillPi2, Still, 0.0, 0.050),
            score(StillPi2, Current, 0.3, 0.090),
            score(RandomisedPi2, Still, 0.0, 0.054),
            score(RandomisedPi2, Current, 0.3, 0.080),
            score(Mpc, Current, 0.3, 0.085),
            score(RandomisedPi2, Delay, 2.0, 0.090),
            score(Mpc, Delay, 2.0, 0.120),
            score(ContinuousStillPi2, Current, 0.3, 0.070),
            score(ContinuousRandomisedPi2, Current, 0.3, 0.095),
        ];
        let falling = [point(0.0, 0.8), point(0.5, 0.6), point(2.0, 0.6)];
        let c = claims(&scores, &falling);
        let verdicts: Vec<Verdict> = c.iter().map(|c| c.verdict).collect();
        // +0.026 against +0.040; 0.080 < 0.085 and 0.090 < 0.120; 0.054 ≤ 1.1 × 0.050; falls;
        // the better continuous policy 0.070 < 0.085.
        assert_eq!(verdicts, [Verdict::Held; 5]);
        assert!(
            c[4].measured.contains("still-water continuous π₂ 0.0700")
                && c[4].measured.contains("cem —"),
            "{}",
            c[4].measured
        );
        assert!(
            c[0].measured.contains("+0.0400") && c[0].measured.contains("+0.0260"),
            "{}",
            c[0].measured
        );

        scores[4].error = 0.075; // MPC better under the current
        scores[2].error = 0.056; // 12 % worse in still water
        scores[7].error = 0.076; // and than both continuous policies
        let rising = [point(0.0, 0.5), point(0.5, 0.6)];
        let c = claims(&scores, &rising);
        assert_eq!(c[1].verdict, Verdict::NotHeld);
        assert_eq!(c[2].verdict, Verdict::NotHeld);
        assert_eq!(c[3].verdict, Verdict::NotHeld);
        assert_eq!(c[4].verdict, Verdict::NotHeld);

        let c = claims(&scores[..2], &[]);
        assert!(c.iter().all(|c| c.verdict == Verdict::NotMeasured), "{c:?}");
    }
}
