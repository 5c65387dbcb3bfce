//! Where the learner's scalars go: `metrics.csv` (long format: `step,wall_s,tag,value`),
//! TensorBoard event files in the run folder, and live gauges served as Prometheus text; and
//! [`MetricsCsv`], the reader of what [`ScalarLog`] wrote (the experiments' analysis).

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::tfevents::EventWriter;

/// What a Prometheus series counts: a total that only grows, or a value that goes up and down.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MetricKind {
    /// Monotonic; exported with the `_total` suffix.
    Counter,
    /// Any value.
    Gauge,
}

/// One scalar the learner logs, as `/metrics` exports it.
#[derive(Clone, Copy, Debug)]
pub struct MetricDef {
    /// The scalar's tag in `metrics.csv` and TensorBoard.
    pub tag: &'static str,
    /// Counter or gauge.
    pub kind: MetricKind,
    /// The `# HELP` line.
    pub help: &'static str,
}

impl MetricDef {
    /// `buoy_learner_` + the tag with `/` as `_`, and `_total` for a counter.
    pub fn prometheus_name(&self) -> String {
        let mut name = format!("buoy_learner_{}", self.tag.replace('/', "_"));
        if self.kind == MetricKind::Counter {
            name.push_str("_total");
        }
        name
    }
}

const fn gauge(tag: &'static str, help: &'static str) -> MetricDef {
    MetricDef {
        tag,
        kind: MetricKind::Gauge,
        help,
    }
}

const fn counter(tag: &'static str, help: &'static str) -> MetricDef {
    MetricDef {
        tag,
        kind: MetricKind::Counter,
        help,
    }
}

/// Every scalar the learner exports on `/metrics`. A tag logged but not listed here goes to
/// `metrics.csv` and TensorBoard only; the names are checked unique in the tests.
pub const LEARNER_METRICS: &[MetricDef] = &[
    gauge(
        "loss/q1",
        "First critic's loss (½·MSE on the taken action) at the last update.",
    ),
    gauge("loss/q2", "Second critic's loss at the last update."),
    gauge("loss/policy", "Actor loss at the last update."),
    gauge("loss/alpha", "Temperature loss at the last update."),
    gauge("alpha", "Entropy temperature α."),
    gauge(
        "entropy",
        "Mean policy entropy over the last batch (nats; continuous: −mean log π of the draws).",
    ),
    gauge(
        "loss/smoothness",
        "The continuous actor's temporal smoothness term at the last update (0 when off).",
    ),
    gauge(
        "perf/updates_per_s",
        "Gradient updates per second since the last log.",
    ),
    gauge(
        "perf/env_steps_per_s",
        "Environment steps per second of all actors since the last log.",
    ),
    gauge(
        "perf/batch_wait_fraction",
        "Fraction of time the training thread waited for a batch.",
    ),
    counter(
        "progress/env_steps",
        "Environment steps the actors have reported.",
    ),
    gauge(
        "progress/policy_version",
        "Newest published policy version.",
    ),
    counter("progress/episodes", "Episodes the actors have reported."),
    counter(
        "progress/updates_redone",
        "Updates done again in this run folder after learner restarts (the updates mark).",
    ),
    counter(
        "replay/priority_updates",
        "Items whose priority a replay shard set from a TD error.",
    ),
    counter(
        "replay/priority_missing",
        "Priority updates skipped: the shard no longer held the item.",
    ),
    counter(
        "replay/priority_dropped",
        "Priority updates dropped: queue full or call failed.",
    ),
    gauge(
        "replay/beta",
        "Importance-sampling exponent β of prioritized replay.",
    ),
    gauge(
        "train/episode_return",
        "Mean return of the actors' episodes since the last log.",
    ),
    gauge(
        "train/return_base",
        "Mean r_base part of the actors' episode returns.",
    ),
    gauge(
        "train/return_bonus",
        "Mean streak-bonus part of the actors' episode returns.",
    ),
    gauge(
        "train/return_rope",
        "Mean r_rope part of the actors' episode returns.",
    ),
    gauge(
        "train/tracking_error",
        "Mean tracking error of the actors' episodes.",
    ),
    gauge(
        "train/settled_error",
        "Mean settled error of the actors' episodes.",
    ),
    gauge(
        "eval/path1_error",
        "path1 tracking error of the last evaluation.",
    ),
    gauge(
        "eval/path2_error",
        "path2 tracking error of the last evaluation.",
    ),
    gauge(
        "eval/env1_tracking_error",
        "Mean tracking error of the seeded Env1 episodes.",
    ),
    gauge(
        "eval/env2_tracking_error",
        "Mean tracking error of the seeded Env2 episodes.",
    ),
    gauge(
        "eval/env1_settled_error",
        "Mean settled error of the seeded Env1 episodes.",
    ),
    gauge(
        "eval/env2_settled_error",
        "Mean settled error of the seeded Env2 episodes.",
    ),
    gauge(
        "eval/env1_hit_rate",
        "Hit rate of the seeded Env1 episodes.",
    ),
    gauge(
        "eval/env2_hit_rate",
        "Hit rate of the seeded Env2 episodes.",
    ),
    gauge(
        "eval/env1_return_base",
        "Mean r_base return of the seeded Env1 episodes.",
    ),
    gauge(
        "eval/env2_return_base",
        "Mean r_base return of the seeded Env2 episodes.",
    ),
    gauge(
        "eval/env1_return_bonus",
        "Mean bonus return of the seeded Env1 episodes.",
    ),
    gauge(
        "eval/env2_return_bonus",
        "Mean bonus return of the seeded Env2 episodes.",
    ),
    gauge(
        "eval/env1_return_rope",
        "Mean r_rope return of the seeded Env1 episodes.",
    ),
    gauge(
        "eval/env2_return_rope",
        "Mean r_rope return of the seeded Env2 episodes.",
    ),
];

/// The newest value of every exported scalar, for `/metrics`.
#[derive(Debug)]
pub struct Gauges {
    defs: &'static [MetricDef],
    values: Mutex<BTreeMap<&'static str, f64>>,
}

impl Default for Gauges {
    fn default() -> Self {
        Self::new(LEARNER_METRICS)
    }
}

impl Gauges {
    /// Exports the scalars of `defs`.
    pub fn new(defs: &'static [MetricDef]) -> Self {
        Self {
            defs,
            values: Mutex::new(BTreeMap::new()),
        }
    }

    /// Sets `tag` to `value` (ignored when `tag` is not exported). O(defs).
    pub fn set(&self, tag: &str, value: f64) {
        let Some(def) = self.defs.iter().find(|d| d.tag == tag) else {
            return;
        };
        if let Ok(mut v) = self.values.lock() {
            v.insert(def.tag, value);
        }
    }

    /// Prometheus text exposition (format 0.0.4): `# HELP`, `# TYPE` and the value of every
    /// exported scalar set so far, in the catalogue's order.
    pub fn render(&self) -> String {
        let mut out = String::new();
        if let Ok(v) = self.values.lock() {
            for def in self.defs {
                let Some(value) = v.get(def.tag) else {
                    continue;
                };
                let name = def.prometheus_name();
                let kind = match def.kind {
                    MetricKind::Counter => "counter",
                    MetricKind::Gauge => "gauge",
                };
                out.push_str(&format!(
                    "# HELP {name} {}\n# TYPE {name} {kind}\n{name} {value}\n",
                    def.help
                ));
            }
        }
        out
    }
}

/// The scalar log of one run.
#[derive(Debug)]
pub struct ScalarLog {
    csv: BufWriter<File>,
    tb: EventWriter,
    gauges: Arc<Gauges>,
}

impl ScalarLog {
    /// Opens (appending, for a resumed run) `run_dir/metrics.csv` and a new event file.
    pub fn open(run_dir: &Path, gauges: Arc<Gauges>) -> std::io::Result<Self> {
        std::fs::create_dir_all(run_dir)?;
        let path = run_dir.join("metrics.csv");
        let new = !path.exists();
        let mut csv = BufWriter::new(OpenOptions::new().create(true).append(true).open(&path)?);
        if new {
            writeln!(csv, "step,wall_s,tag,value")?;
        }
        Ok(Self {
            csv,
            tb: EventWriter::create(run_dir)?,
            gauges,
        })
    }

    /// Records `values` at update `step`.
    pub fn write(&mut self, step: u64, wall_s: f64, values: &[(&str, f64)]) -> std::io::Result<()> {
        for (tag, v) in values {
            writeln!(self.csv, "{step},{wall_s:.3},{tag},{v}")?;
            self.gauges.set(tag, *v);
        }
        self.tb.scalars(step, values)
    }

    /// Flushes both files.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.csv.flush()?;
        self.tb.flush()
    }
}

/// A `metrics.csv` that cannot be read back.
#[derive(Debug, thiserror::Error)]
pub enum MetricsCsvError {
    /// The file cannot be read.
    #[error("cannot read {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A line that is not `step,wall_s,tag,value`.
    #[error("{}: line {line}: {problem}", path.display())]
    Line {
        /// The file.
        path: PathBuf,
        /// The line (from 1).
        line: usize,
        /// What is wrong.
        problem: String,
    },
}

/// A run's `metrics.csv` read back (what [`ScalarLog`] wrote): tag → (step, value) in
/// order.
pub struct MetricsCsv {
    tags: HashMap<String, Vec<(u64, f64)>>,
}

impl MetricsCsv {
    /// Reads `path`.
    pub fn read(path: &Path) -> Result<Self, MetricsCsvError> {
        let text = std::fs::read_to_string(path).map_err(|source| MetricsCsvError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text).map_err(|(line, problem)| MetricsCsvError::Line {
            path: path.to_path_buf(),
            line,
            problem,
        })
    }

    /// Parses `step,wall_s,tag,value` lines (the first is the header).
    /// A bad line is returned as (line number, what is wrong).
    pub fn parse(text: &str) -> Result<Self, (usize, String)> {
        let mut tags: HashMap<String, Vec<(u64, f64)>> = HashMap::new();
        for (i, line) in text.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            let mut f = line.split(',');
            let (Some(step), Some(_), Some(tag), Some(value)) =
                (f.next(), f.next(), f.next(), f.next())
            else {
                return Err((i + 1, "expected step,wall_s,tag,value".into()));
            };
            let step: u64 = step
                .parse()
                .map_err(|e| (i + 1, format!("step `{step}`: {e}")))?;
            let value: f64 = value
                .parse()
                .map_err(|e| (i + 1, format!("value `{value}`: {e}")))?;
            tags.entry(tag.to_string()).or_default().push((step, value));
        }
        Ok(Self { tags })
    }

    /// The points of `tag` (empty when never logged).
    pub fn get(&self, tag: &str) -> &[(u64, f64)] {
        self.tags.get(tag).map_or(&[], Vec::as_slice)
    }

    /// Environment steps at update `u`, interpolated between the logged `progress/env_steps`.
    pub fn env_steps_at(&self, u: u64) -> f64 {
        let p = self.get("progress/env_steps");
        let Some(&(u_last, s_last)) = p.last() else {
            return u as f64;
        };
        let k = p.partition_point(|&(x, _)| x < u);
        if k == 0 {
            let (u0, s0) = p[0];
            return s0 * u as f64 / (u0.max(1) as f64);
        }
        if k >= p.len() {
            return s_last * u as f64 / (u_last.max(1) as f64);
        }
        let ((u0, s0), (u1, s1)) = (p[k - 1], p[k]);
        if u1 == u0 {
            return s1;
        }
        s0 + (s1 - s0) * (u - u0) as f64 / (u1 - u0) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exported_names_are_valid_and_unique() {
        let mut names = std::collections::HashSet::new();
        for def in LEARNER_METRICS {
            let name = def.prometheus_name();
            assert!(
                name.chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_'),
                "{name}"
            );
            assert!(names.insert(name.clone()), "two tags export as {name}");
            assert!(!def.help.is_empty() && !def.help.contains('\n'), "{name}");
        }
    }

    #[test]
    fn render_writes_help_type_and_counters_with_total() {
        let g = Gauges::default();
        g.set("progress/env_steps", 1234.0);
        g.set("alpha", 0.5);
        g.set("not/exported", 9.0);
        let text = g.render();
        assert_eq!(
            text,
            "# HELP buoy_learner_alpha Entropy temperature α.\n\
             # TYPE buoy_learner_alpha gauge\n\
             buoy_learner_alpha 0.5\n\
             # HELP buoy_learner_progress_env_steps_total Environment steps the actors have reported.\n\
             # TYPE buoy_learner_progress_env_steps_total counter\n\
             buoy_learner_progress_env_steps_total 1234\n"
        );
    }
}
