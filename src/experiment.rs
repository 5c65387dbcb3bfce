//! `buoy experiment paper` and `buoy experiment robustness`: flags to
//! `buoy_experiment::PaperOptions`, results to stdout.

use anyhow::Context;
use buoy_experiment::{Budget, PaperOptions};

use buoy::cli::{BudgetArg, ExperimentArgs};

fn options(args: &ExperimentArgs) -> anyhow::Result<PaperOptions> {
    Ok(PaperOptions {
        budget: match args.budget {
            BudgetArg::Smoke => Budget::Smoke,
            BudgetArg::Quick => Budget::Quick,
            BudgetArg::Full => Budget::Full,
        },
        seeds: args.seeds.map(u64::from),
        steps: args.steps,
        jobs: args.jobs.map(usize::from),
        out: args.out.clone(),
        config: args.config.clone(),
        preset: args.preset.preset(),
        exe: std::env::current_exe().context("cannot find the buoy binary")?,
    })
}

/// Prints the results as one JSON object (`--json`), or each claim's verdict and the report.
fn print(
    args: &ExperimentArgs,
    results: &impl serde::Serialize,
    claims: &[buoy_experiment::paper::results::Claim],
    out: &std::path::Path,
) -> anyhow::Result<()> {
    if args.json {
        println!("{}", serde_json::to_string(results)?);
    } else {
        for c in claims {
            println!("{:<13} {}", c.verdict.label(), c.claim);
        }
        println!("report: {}", out.join("report.md").display());
    }
    Ok(())
}

/// Runs `buoy experiment paper`.
pub fn paper(args: &ExperimentArgs) -> anyhow::Result<()> {
    let (results, out) = buoy_experiment::paper(&options(args)?)?;
    print(args, &results, &results.claims, &out)
}

/// Runs `buoy experiment robustness`.
pub fn robustness(args: &ExperimentArgs) -> anyhow::Result<()> {
    let (results, out) = buoy_experiment::robustness(&options(args)?)?;
    print(args, &results, &results.claims, &out)
}
