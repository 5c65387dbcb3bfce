//! Where the learner's scalars go: `metrics.csv` (long format: `step,wall_s,tag,value`),
//! TensorBoard event files in the run folder, and live gauges served as Prometheus text; and
//! [`MetricsCsv`], the reader of what [`ScalarLog`] wrote (the experiments' analysis).

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::tfevents::EventWriter;

/// The newest value of every scalar, for `/metrics`.
#[derive(Debug, Default)]
pub struct Gauges {
    values: Mutex<BTreeMap<String, f64>>,
}

impl Gauges {
    /// Sets `tag` to `value`.
    pub fn set(&self, tag: &str, value: f64) {
        if let Ok(mut v) = self.values.lock() {
            v.insert(tag.to_string(), value);
        }
    }

    /// Prometheus text exposition: `buoy_learner_<tag with / as _>` gauges.
    pub fn render(&self) -> String {
        let mut out = String::new();
        if let Ok(v) = self.values.lock() {
            for (tag, value) in v.iter() {
                let name: String = tag
                    .chars()
                    .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                    .collect();
                out.push_str(&format!(
                    "# TYPE buoy_learner_{name} gauge\nbuoy_learner_{name} {value}\n"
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
    #[error("cannot read {}: {source}", path.display())]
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
