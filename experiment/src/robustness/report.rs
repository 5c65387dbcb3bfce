//! The robustness experiment's figures and markdown report.

use std::fmt::Write as _;
use std::path::Path;

use buoy_plot::{self as plot, Series};

use super::grid::{DELAYS, Factor, Group, HEADINGS, NOISE, SPEEDS};
use super::plan::RANDOMISED_STEPS;
use super::results::{RobustnessResults, current_mean, mean_of};
use crate::stages::clock;
use crate::{ExperimentError, io};

/// The figures; returns their paths relative to `out`.
pub fn draw(r: &RobustnessResults, out: &Path) -> Result<Vec<String>, ExperimentError> {
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let mut names = Vec::new();
    let level_mean = |g: Group, factor: Factor, level: f64| {
        if level == 0.0 {
            mean_of(&r.scores, g, Factor::Still, 0.0)
        } else {
            mean_of(&r.scores, g, factor, level)
        }
    };
    let mut lines = |file: &str, title: &str, x: &str, pts: &dyn Fn(Group) -> Vec<(f64, f64)>| {
        let series: Vec<Series> = Group::ALL
            .iter()
            .map(|&g| Series::new(g.label(), pts(g)))
            .collect();
        names.push(format!("figures/{file}"));
        plot::lines(&dir.join(file), title, x, "mean tracking error", &series)
    };
    lines(
        "current_speed.png",
        "tracking error against current speed (mean over four headings)",
        "current speed (units/s)",
        &|g| {
            SPEEDS
                .iter()
                .filter_map(|&s| Some((s, level_mean(g, Factor::Current, s)?)))
                .collect()
        },
    )?;
    lines(
        "noise.png",
        "tracking error against sensor noise",
        "noise σ",
        &|g| {
            NOISE
                .iter()
                .filter_map(|&s| Some((s, level_mean(g, Factor::Noise, s)?)))
                .collect()
        },
    )?;
    lines(
        "delay.png",
        "tracking error against actuation delay",
        "delay (steps)",
        &|g| {
            DELAYS
                .iter()
                .filter_map(|&k| Some((f64::from(k), level_mean(g, Factor::Delay, f64::from(k))?)))
                .collect()
        },
    )?;
    // Heading × speed: one line per heading (the report's table holds the same numbers).
    for (g, file) in [
        (Group::StillPi2, "heading_still.png"),
        (Group::RandomisedPi2, "heading_randomised.png"),
        (Group::ContinuousStillPi2, "heading_continuous_still.png"),
        (
            Group::ContinuousRandomisedPi2,
            "heading_continuous_randomised.png",
        ),
    ] {
        let series: Vec<Series> = HEADINGS
            .iter()
            .map(|&h| {
                let pts = SPEEDS
                    .iter()
                    .filter_map(|&sp| Some((sp, current_mean(&r.scores, g, sp, h)?)))
                    .collect();
                Series::new(format!("heading {:.0}°", h.to_degrees()), pts)
            })
            .collect();
        names.push(format!("figures/{file}"));
        plot::lines(
            &dir.join(file),
            &format!("{}: tracking error by current heading and speed", g.label()),
            "current speed (units/s)",
            "mean tracking error",
            &series,
        )?;
    }
    // The learned points joined in the order of their cost; the scripted ones as crosses.
    let learned: Vec<(f64, f64)> = r
        .switching
        .iter()
        .filter(|p| p.penalty.is_some())
        .map(|p| (p.switch_rate, p.error))
        .collect();
    let mut pts = vec![Series::new("π₂ by switching cost (0 → 8)", learned)];
    for p in r.switching.iter().filter(|p| p.penalty.is_none()) {
        let (x, y, d) = (p.switch_rate, p.error, 0.01);
        pts.push(Series::new(
            p.controller.clone(),
            vec![(x - d, y), (x + d, y), (x, y), (x, y - d), (x, y + d)],
        ));
    }
    names.push("figures/switching.png".into());
    plot::lines(
        &dir.join("switching.png"),
        "tracking error against action-switch rate",
        "action-switch rate",
        "mean tracking error",
        &pts,
    )?;
    Ok(names)
}

/// What the learned policies see, in words.
fn policy_input_sentence(p: &buoy_sim::PolicyInputConfig) -> String {
    let mut parts = Vec::new();
    if p.previous_actions > 0 {
        parts.push(format!("their last {} actions", p.previous_actions));
    }
    if p.previous_observations > 0 {
        parts.push(format!(
            "their last {} observations",
            p.previous_observations
        ));
    }
    if p.relative {
        parts.push("the robot relative to the buoy".to_string());
    }
    if parts.is_empty() {
        "The learned policies see the observation alone (the paper's input).".into()
    } else {
        format!(
            "The learned policies see {} beside the observation (`[env.policy_input]`).",
            parts.join(", ")
        )
    }
}

/// The markdown report.
pub fn report(r: &RobustnessResults, figures: &[String], wall_s: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Robustness — `{}` budget\n\nWritten by `buoy experiment robustness --budget {}` on 2 cores: this invocation took {}, the stages' own wall times add up to {} (every invocation that worked on this folder). \
         π₂ (Env2, μ = 5, the `{}` preset) trained for {} environment steps per run in still water and with switching costs, \
         and {} with domain randomisation (`[env.randomize]`'s defaults), seeds {:?}, over the paper's five actions and \
         over continuous actions on the unit disc (the `continuous` preset's changes: continuous SAC, γ 0.95, the evaluated \
         policy averaged); each evaluation is \
         path1, path2 and {} seeded Env2 episodes, one disturbance at a time; the error is the mean of the three tracking \
         errors. MPC plans over the five actions with the still-water model; \"MPC told the current\" plans with the true mean current (the bound \
         on what inferring the current can buy); CEM plans over the disc (horizon 2) with the still-water model. {}\n",
        r.budget,
        r.budget,
        clock(wall_s),
        clock(
            r.stage_seconds
                .iter()
                .filter(|(k, _)| k.as_str() != "total")
                .map(|(_, v)| v)
                .sum()
        ),
        r.preset,
        r.steps,
        RANDOMISED_STEPS * r.steps,
        r.seeds,
        r.episodes,
        policy_input_sentence(&r.policy_input)
    );
    crate::paper::report::claims_table(&mut s, "## Claims", &r.claims);
    let _ = writeln!(
        s,
        "\n## Each disturbance at each level\n\nMean tracking error (over headings for currents, over seeds for the learned policies):\n"
    );
    let _ = writeln!(
        s,
        "| factor | level | {} |\n| --- | --- | {} |",
        Group::ALL.map(Group::label).join(" | "),
        Group::ALL.map(|_| "---").join(" | ")
    );
    let mut rows: Vec<(Factor, f64)> = vec![(Factor::Still, 0.0)];
    rows.extend(SPEEDS[1..].iter().map(|&v| (Factor::Current, v)));
    rows.push((Factor::Depth, 1.0));
    rows.extend(NOISE[1..].iter().map(|&v| (Factor::Noise, v)));
    rows.extend(DELAYS[1..].iter().map(|&v| (Factor::Delay, f64::from(v))));
    for (factor, level) in rows {
        let cells: Vec<String> = Group::ALL
            .iter()
            .map(|&g| {
                mean_of(&r.scores, g, factor, level).map_or("—".into(), |v| format!("{v:.4}"))
            })
            .collect();
        let _ = writeln!(s, "| {factor} | {level} | {} |", cells.join(" | "));
    }
    let _ = writeln!(
        s,
        "\nDepth variation moves the robot up and down only: it changes the cables and r_rope, not the horizontal tracking error, so its row equals still water's."
    );
    for (g, _) in Group::LEARNED {
        let _ = writeln!(
            s,
            "\n**{}: heading × current speed** (mean tracking error)\n\n| heading | {} |\n| --- | {} |",
            g.label(),
            SPEEDS[1..]
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(" | "),
            vec!["---"; SPEEDS.len() - 1].join(" | ")
        );
        for &h in &HEADINGS {
            let cells: Vec<String> = SPEEDS[1..]
                .iter()
                .map(|&sp| {
                    current_mean(&r.scores, g, sp, h).map_or("—".into(), |v| format!("{v:.4}"))
                })
                .collect();
            let _ = writeln!(s, "| {:.0}° | {} |", h.to_degrees(), cells.join(" | "));
        }
    }
    let _ = writeln!(
        s,
        "\n## Smoothness: switching cost against tracking\n\nStill water; learned policies mean ± sd over their seeds.\n\n| controller | switching cost | seeds | action-switch rate | mean tracking error |\n| --- | --- | --- | --- | --- |"
    );
    for p in &r.switching {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} ± {:.3} | {:.4} ± {:.4} |",
            p.controller,
            p.penalty.map_or("—".into(), |v| v.to_string()),
            p.seeds,
            p.switch_rate,
            p.switch_rate_sd,
            p.error,
            p.error_sd
        );
    }
    let _ = writeln!(s, "\n## Figures\n");
    for f in figures {
        let _ = writeln!(s, "![{f}]({f})\n");
    }
    let _ = writeln!(
        s,
        "## Files\n\n- `results.json`: the grid, every score, the trade-off and the claims\n- `data/robustness.csv`, `data/switching.csv`\n- `runs/`: the training runs; `train-*.toml`: their configs; `logs/`"
    );
    s
}

#[cfg(test)]
mod tests {
    use super::policy_input_sentence;
    use buoy_sim::PolicyInputConfig;

    #[test]
    fn the_report_says_what_the_policies_see() {
        assert_eq!(
            policy_input_sentence(&PolicyInputConfig::default()),
            "The learned policies see the observation alone (the paper's input)."
        );
        let history = PolicyInputConfig {
            previous_actions: 2,
            previous_observations: 2,
            relative: false,
        };
        assert_eq!(
            policy_input_sentence(&history),
            "The learned policies see their last 2 actions, their last 2 observations beside the \
             observation (`[env.policy_input]`)."
        );
    }
}
