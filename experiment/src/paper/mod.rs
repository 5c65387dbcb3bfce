//! `experiment paper`: the paper's section 5 — what it runs, the pipeline that runs it, and
//! what it makes of the runs.
//!
//! - [`plan`]: what an experiment runs (budget, seeds, settings) and where its files go;
//! - [`pipeline`]: the stages, from the bonus sweep to the winch ([`paper`](pipeline::paper));
//! - [`analysis`]: runs → tables, figures and data files ([`results`] holds them);
//! - [`claims`] and [`report`]: the paper's claims checked and the markdown report.
//!
//! The robustness experiment (`crate::robustness`) reuses the plan's budgets and training
//! jobs and the claims' vocabulary.

pub mod analysis;
pub mod claims;
pub mod pipeline;
pub mod plan;
pub mod report;
pub mod results;

pub use pipeline::paper;
pub use plan::{Budget, PaperOptions};
