//! The rate limiter of a replay table (Reverb's `MinSize` and `SampleToInsertRatio`).
//!
//! It keeps `diff = samples_per_insert · inserts − samples` (items, not batches) inside
//! `[min_diff, max_diff]` with `min_diff = spi · min_size − error_buffer` and
//! `max_diff = spi · min_size + error_buffer`: inserts wait while the learner lags, samples wait
//! while the actors lag. Before the table holds `min_size` items inserts always pass and samples
//! always wait. A batch is admitted when one more item would be, then counted whole, so the
//! limiter may overshoot by up to one batch, which the other side then repays; this cannot
//! deadlock for any batch size. Every check is O(1).

use buoy_base::InvalidSetting;
use serde::{Deserialize, Serialize};

/// Rate limiter settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RateLimiterConfig {
    /// Items the table must hold before sampling starts.
    pub min_size: u64,
    /// Target samples per inserted item; `None` is Reverb's `MinSize` (no ratio enforced).
    pub samples_per_insert: Option<f64>,
    /// Slack around the target ratio, in sampled items (≥ max(1, samples_per_insert)).
    pub error_buffer: f64,
}

impl Default for RateLimiterConfig {
    fn default() -> Self {
        Self {
            min_size: 1000,
            samples_per_insert: None,
            error_buffer: 1000.0,
        }
    }
}

impl RateLimiterConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if let Some(spi) = self.samples_per_insert {
            if !(spi.is_finite() && spi > 0.0) {
                return InvalidSetting::err(
                    "rate_limiter.samples_per_insert",
                    format!("must be > 0, got {spi}"),
                );
            }
            if !(self.error_buffer.is_finite() && self.error_buffer >= spi.max(1.0)) {
                return InvalidSetting::err(
                    "rate_limiter.error_buffer",
                    format!(
                        "must be >= max(1, samples_per_insert) = {}, got {}",
                        spi.max(1.0),
                        self.error_buffer
                    ),
                );
            }
        }
        Ok(())
    }
}

/// The limiter's state, for `Info` and metrics: enough to see why a side is waiting.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RateLimiterState {
    /// `spi · inserts − samples` (0 without a ratio).
    pub diff: f64,
    /// Whether an insert would pass now.
    pub can_insert: bool,
    /// Whether a sample would pass now.
    pub can_sample: bool,
    /// Insert calls that had to wait.
    pub insert_waits: u64,
    /// Sample calls that had to wait.
    pub sample_waits: u64,
    /// Waits that ran out of time.
    pub timeouts: u64,
}

/// The limiter of one table.
#[derive(Clone, Debug)]
pub struct RateLimiter {
    cfg: RateLimiterConfig,
    inserts: u64,
    samples: u64,
    /// Waits and timeouts, counted by the table's callers.
    pub(crate) insert_waits: u64,
    pub(crate) sample_waits: u64,
    pub(crate) timeouts: u64,
}

impl RateLimiter {
    /// A limiter with nothing inserted or sampled.
    pub fn new(cfg: RateLimiterConfig) -> Self {
        Self {
            cfg,
            inserts: 0,
            samples: 0,
            insert_waits: 0,
            sample_waits: 0,
            timeouts: 0,
        }
    }

    /// A limiter that has already seen `inserts` inserted and `samples` sampled items (a
    /// restored checkpoint).
    pub(crate) fn with_counts(cfg: RateLimiterConfig, inserts: u64, samples: u64) -> Self {
        Self {
            inserts,
            samples,
            ..Self::new(cfg)
        }
    }

    /// The settings.
    pub fn config(&self) -> &RateLimiterConfig {
        &self.cfg
    }

    fn diff(&self) -> f64 {
        match self.cfg.samples_per_insert {
            Some(spi) => spi * self.inserts as f64 - self.samples as f64,
            None => 0.0,
        }
    }

    fn bounds(&self, spi: f64) -> (f64, f64) {
        let centre = spi * self.cfg.min_size as f64;
        (
            centre - self.cfg.error_buffer,
            centre + self.cfg.error_buffer,
        )
    }

    /// Whether one more item may be inserted into a table holding `size` items.
    pub fn can_insert(&self, size: u64) -> bool {
        match self.cfg.samples_per_insert {
            _ if size < self.cfg.min_size => true,
            None => true,
            Some(spi) => self.diff() + spi <= self.bounds(spi).1,
        }
    }

    /// Whether one more item may be sampled from a table holding `size` items.
    pub fn can_sample(&self, size: u64) -> bool {
        if size == 0 || size < self.cfg.min_size {
            return false;
        }
        match self.cfg.samples_per_insert {
            None => true,
            Some(spi) => self.diff() - 1.0 >= self.bounds(spi).0,
        }
    }

    /// Counts inserted items.
    pub fn record_insert(&mut self, items: u64) {
        self.inserts += items;
    }

    /// Counts sampled items.
    pub fn record_sample(&mut self, items: u64) {
        self.samples += items;
    }

    /// Items inserted and sampled so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.inserts, self.samples)
    }

    /// The state for a table holding `size` items.
    pub fn state(&self, size: u64) -> RateLimiterState {
        RateLimiterState {
            diff: self.diff(),
            can_insert: self.can_insert(size),
            can_sample: self.can_sample(size),
            insert_waits: self.insert_waits,
            sample_waits: self.sample_waits,
            timeouts: self.timeouts,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_size_blocks_sampling_until_reached() {
        let mut l = RateLimiter::new(RateLimiterConfig {
            min_size: 3,
            ..Default::default()
        });
        assert!(!l.can_sample(0) && !l.can_sample(2));
        l.record_insert(3);
        assert!(l.can_sample(3));
        assert!(l.can_insert(3), "MinSize never blocks inserts");
    }

    #[test]
    fn sample_to_insert_ratio_keeps_diff_in_its_buffer() {
        let cfg = RateLimiterConfig {
            min_size: 10,
            samples_per_insert: Some(2.0),
            error_buffer: 4.0,
        };
        cfg.validate().expect("valid");
        let mut l = RateLimiter::new(cfg);
        // Bounds: centre 20, [16, 24]. Up to min size inserts pass freely.
        l.record_insert(10);
        assert_eq!(l.diff(), 20.0);
        assert!(l.can_sample(10));
        // Two more inserts reach diff 24: a third would exceed max_diff.
        l.record_insert(2);
        assert!(!l.can_insert(12), "the learner lags: inserts wait");
        l.record_sample(3);
        assert!(l.can_insert(12), "sampling released the insert");
        // Sampling down to diff 16 is allowed, below it waits.
        l.record_sample(5);
        assert_eq!(l.diff(), 16.0);
        assert!(!l.can_sample(12), "the actors lag: samples wait");
        let s = l.state(12);
        assert!(s.can_insert && !s.can_sample);
    }

    #[test]
    fn an_error_buffer_smaller_than_the_ratio_is_refused() {
        let cfg = RateLimiterConfig {
            min_size: 1,
            samples_per_insert: Some(8.0),
            error_buffer: 2.0,
        };
        assert!(cfg.validate().is_err());
    }
}
