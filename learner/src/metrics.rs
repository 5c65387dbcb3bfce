//! Where the learner's scalars go: `metrics.csv` (long format: `step,wall_s,tag,value`),
//! TensorBoard event files in the run folder, and live gauges served as Prometheus text.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;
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
