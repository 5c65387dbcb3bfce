//! [`ReplayTable`]: storage + sampler + FIFO remover + rate limiter.
//!
//! Storage is columnar and fixed-size: slot `key % capacity` holds the item with that key, so
//! the live keys are always the contiguous range `next_key − size .. next_key` and a key lookup
//! is O(1). Bytes per item: 8·obs_dim (obs and next_obs, f32) + 4 (a discrete action's index,
//! or 4·action_dim for a continuous action's values) + 4 (reward) + 1 (flags: terminated,
//! truncated, n-step count) + 8 (policy version), plus 16 for the prioritized sampler's sum
//! tree.

use buoy_base::InvalidSetting;
use buoy_proto::{ActionSpec, BatchLimits, Transitions};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::{RateLimiter, RateLimiterConfig, RateLimiterState, ReplayError, SumTree};

/// How items are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SamplerConfig {
    /// Every live item equally likely.
    Uniform,
    /// P(i) ∝ (p_i + eps)^α (Schaul et al. 2016); new items get the largest priority seen.
    Prioritized {
        /// Priority exponent α (0 = uniform).
        alpha: f64,
        /// Importance-weight exponent β.
        beta: f64,
        /// Added to every priority so none is exactly zero.
        eps: f64,
    },
}

impl SamplerConfig {
    /// The sampler's name in `Info`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Uniform => "uniform",
            Self::Prioritized { .. } => "prioritized",
        }
    }

    /// The prioritized sampler with exponents `alpha` and `beta` and eps 1e-6.
    pub fn prioritized(alpha: f64, beta: f64) -> Self {
        Self::Prioritized {
            alpha,
            beta,
            eps: 1e-6,
        }
    }
}

/// Settings of one table.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TableConfig {
    /// Items held at most; the oldest is removed first when full.
    pub capacity: usize,
    /// Observation length of every item.
    pub obs_dim: usize,
    /// Discrete actions are in 0..num_actions.
    pub num_actions: u32,
    /// Values of a continuous action (points of the unit ball); 0: the actions are discrete.
    pub action_dim: usize,
    /// Most rows accepted in one inserted batch.
    pub max_batch_rows: usize,
    /// How items are drawn.
    pub sampler: SamplerConfig,
    /// When inserts and samples wait.
    pub rate_limiter: RateLimiterConfig,
    /// Seed of the sampling RNG.
    pub seed: u64,
}

impl Default for TableConfig {
    fn default() -> Self {
        Self {
            capacity: 1_000_000,
            obs_dim: 11,
            num_actions: 5,
            action_dim: 0,
            max_batch_rows: 65_536,
            sampler: SamplerConfig::Uniform,
            rate_limiter: RateLimiterConfig::default(),
            seed: 0,
        }
    }
}

impl TableConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if self.capacity == 0 || self.capacity > 1 << 32 {
            return InvalidSetting::err(
                "capacity",
                format!("must be in 1..=2^32, got {}", self.capacity),
            );
        }
        if self.obs_dim == 0 || self.obs_dim > 4096 {
            return InvalidSetting::err(
                "obs_dim",
                format!("must be in 1..=4096, got {}", self.obs_dim),
            );
        }
        if self.num_actions == 0 {
            return InvalidSetting::err("num_actions", "must be at least 1");
        }
        if self.action_dim > 64 {
            return InvalidSetting::err(
                "action_dim",
                format!("must be in 0..=64, got {}", self.action_dim),
            );
        }
        if self.max_batch_rows == 0 {
            return InvalidSetting::err("max_batch_rows", "must be at least 1");
        }
        if self.rate_limiter.min_size > self.capacity as u64 {
            return InvalidSetting::err(
                "rate_limiter.min_size",
                format!(
                    "{} exceeds the capacity {}: sampling could never start",
                    self.rate_limiter.min_size, self.capacity
                ),
            );
        }
        if let SamplerConfig::Prioritized { alpha, beta, eps } = self.sampler {
            for (key, v) in [
                ("sampler.alpha", alpha),
                ("sampler.beta", beta),
                ("sampler.eps", eps),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return InvalidSetting::err(key, format!("must be finite and >= 0, got {v}"));
                }
            }
            if eps == 0.0 {
                return InvalidSetting::err(
                    "sampler.eps",
                    "must be > 0 so that no item has zero probability",
                );
            }
        }
        self.rate_limiter.validate()
    }

    /// The actions the table stores.
    pub fn actions(&self) -> ActionSpec {
        match self.action_dim {
            0 => ActionSpec::Discrete(self.num_actions),
            d => ActionSpec::Continuous(d),
        }
    }

    /// The batch limits inserted batches are checked against.
    pub fn batch_limits(&self) -> BatchLimits {
        BatchLimits {
            obs_dim: self.obs_dim,
            actions: self.actions(),
            max_rows: self.max_batch_rows,
        }
    }
}

/// Result of an insert: rows got keys `first_key .. first_key + items`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InsertOutcome {
    /// Key of the first row.
    pub first_key: u64,
    /// Rows inserted.
    pub items: u32,
    /// Items held after the insert.
    pub table_size: u64,
}

/// A sampled batch with its keys, draw probabilities and importance weights.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledItems {
    /// The rows; `policy_version` is the newest among them.
    pub transitions: Transitions,
    /// Key of each row.
    pub keys: Vec<u64>,
    /// Probability with which each row was drawn.
    pub probability: Vec<f64>,
    /// (N·P(i))^−β normalised by the batch's largest; all 1 for the uniform sampler.
    pub weight: Vec<f32>,
}

/// Counters and state for `Info` and metrics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TableInfo {
    /// Items held.
    pub size: u64,
    /// Capacity.
    pub capacity: u64,
    /// Observation length.
    pub obs_dim: u32,
    /// The actions stored.
    pub actions: ActionSpec,
    /// Sampler name.
    pub sampler: &'static str,
    /// Items ever inserted.
    pub inserted_total: u64,
    /// Items ever sampled.
    pub sampled_total: u64,
    /// Items removed by FIFO overwrite.
    pub removed_total: u64,
    /// Batches refused as malformed.
    pub rejected_batches: u64,
    /// Key the next inserted item gets.
    pub next_key: u64,
    /// The rate limiter.
    pub rate_limiter: RateLimiterState,
}

/// One item's flags byte (see [`ReplayTable`]'s `flags`); `steps` is 1..=MAX_RETURN_STEPS
/// (validated before).
fn flags(terminated: bool, truncated: bool, steps: u32) -> u8 {
    let n = (steps.clamp(1, buoy_proto::MAX_RETURN_STEPS) - 1) as u8;
    u8::from(terminated) | (u8::from(truncated) << 1) | (n << 2)
}

/// The table.
#[derive(Clone, Debug)]
pub struct ReplayTable {
    pub(crate) cfg: TableConfig,
    pub(crate) obs: Vec<f32>,
    pub(crate) next_obs: Vec<f32>,
    /// Discrete actions (empty for a continuous table).
    pub(crate) action: Vec<u32>,
    /// Continuous actions, `[capacity, action_dim]` (empty for a discrete table).
    pub(crate) continuous_action: Vec<f32>,
    pub(crate) reward: Vec<f32>,
    /// Bit 0: terminated, bit 1: truncated, bits 2–7: the row's step count − 1 (an n-step
    /// return's n, at most `MAX_RETURN_STEPS` = 64; 0 for one-step rows, so checkpoints of
    /// one-step tables are unchanged).
    pub(crate) flags: Vec<u8>,
    pub(crate) policy_version: Vec<u64>,
    pub(crate) size: u64,
    pub(crate) next_key: u64,
    pub(crate) priorities: Option<SumTree>,
    pub(crate) max_priority: f64,
    pub(crate) limiter: RateLimiter,
    pub(crate) rng: Pcg64,
    pub(crate) removed_total: u64,
    pub(crate) rejected_batches: u64,
    /// This incarnation of the table (see [`ReplayTable::epoch`]).
    pub(crate) epoch: u64,
}

/// A number that names one incarnation of a table: different at every start of a process and
/// for every table made, never 0.
fn fresh_epoch() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static MADE: AtomicU64 = AtomicU64::new(0);
    let seed = buoy_base::clock::unix_us()
        ^ (u64::from(std::process::id()) << 32)
        ^ MADE
            .fetch_add(1, Ordering::Relaxed)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15);
    buoy_base::draw::SplitMix::new(seed).next_u64() | 1
}

impl ReplayTable {
    /// An empty table. Storage for the full capacity is allocated up front, so memory at
    /// capacity is known from the start.
    pub fn new(cfg: TableConfig) -> Result<Self, ReplayError> {
        cfg.validate()?;
        let c = cfg.capacity;
        Ok(Self {
            obs: vec![0.0; c * cfg.obs_dim],
            next_obs: vec![0.0; c * cfg.obs_dim],
            action: vec![0; if cfg.action_dim == 0 { c } else { 0 }],
            continuous_action: vec![0.0; c * cfg.action_dim],
            reward: vec![0.0; c],
            flags: vec![0; c],
            policy_version: vec![0; c],
            size: 0,
            next_key: 0,
            priorities: matches!(cfg.sampler, SamplerConfig::Prioritized { .. })
                .then(|| SumTree::new(c)),
            max_priority: 1.0,
            limiter: RateLimiter::new(cfg.rate_limiter),
            rng: Pcg64::seed_from_u64(cfg.seed),
            removed_total: 0,
            rejected_batches: 0,
            epoch: fresh_epoch(),
            cfg,
        })
    }

    /// This incarnation of the table: a key drawn from another one (before a restart) may name
    /// another item now, so its priority update is skipped. O(1).
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The settings.
    pub fn config(&self) -> &TableConfig {
        &self.cfg
    }

    /// Items held.
    pub fn size(&self) -> u64 {
        self.size
    }

    /// Whether the rate limiter lets an insert through now. O(1).
    pub fn can_insert(&self) -> bool {
        self.limiter.can_insert(self.size)
    }

    /// Whether the rate limiter lets a sample through now. O(1).
    pub fn can_sample(&self) -> bool {
        self.limiter.can_sample(self.size)
    }

    /// Counts a caller's wait on the limiter (`insert` true for an insert).
    pub fn record_wait(&mut self, insert: bool) {
        if insert {
            self.limiter.insert_waits += 1;
        } else {
            self.limiter.sample_waits += 1;
        }
    }

    /// Counts a batch refused before it reached the table (undecodable on the wire).
    pub fn record_rejected(&mut self) {
        self.rejected_batches += 1;
    }

    /// Counts a wait that ran out of time.
    pub fn record_timeout(&mut self) {
        self.limiter.timeouts += 1;
    }

    pub(crate) fn slot(&self, key: u64) -> usize {
        (key % self.cfg.capacity as u64) as usize
    }

    fn live(&self, key: u64) -> bool {
        key < self.next_key && key >= self.next_key - self.size
    }

    /// Validates and stores a whole batch, removing the oldest items when full. A malformed
    /// batch is refused whole and changes nothing but the rejection counter. The caller
    /// consults the rate limiter first. O(rows · (obs_dim + log capacity)).
    pub fn insert(&mut self, t: &Transitions) -> Result<InsertOutcome, ReplayError> {
        if let Err(e) = t.validate(&self.cfg.batch_limits()) {
            self.rejected_batches += 1;
            return Err(e.into());
        }
        let d = self.cfg.obs_dim;
        let ad = self.cfg.action_dim;
        let first_key = self.next_key;
        let leaf = self.cfg.sampler_leaf(self.max_priority);
        for row in 0..t.rows() {
            let slot = self.slot(self.next_key);
            self.obs[slot * d..(slot + 1) * d].copy_from_slice(&t.obs[row * d..(row + 1) * d]);
            self.next_obs[slot * d..(slot + 1) * d]
                .copy_from_slice(&t.next_obs[row * d..(row + 1) * d]);
            if ad == 0 {
                self.action[slot] = t.action[row];
            } else {
                self.continuous_action[slot * ad..(slot + 1) * ad]
                    .copy_from_slice(&t.continuous_action[row * ad..(row + 1) * ad]);
            }
            self.reward[slot] = t.reward[row];
            self.flags[slot] = flags(t.terminated[row], t.truncated[row], t.steps_of(row));
            self.policy_version[slot] = t.policy_version;
            if let Some(tree) = &mut self.priorities {
                tree.set(slot, leaf);
            }
            if self.size == self.cfg.capacity as u64 {
                self.removed_total += 1;
            } else {
                self.size += 1;
            }
            self.next_key += 1;
        }
        self.limiter.record_insert(t.rows() as u64);
        Ok(InsertOutcome {
            first_key,
            items: t.rows() as u32,
            table_size: self.size,
        })
    }

    fn uniform(&mut self) -> f64 {
        buoy_base::draw::uniform(&mut self.rng)
    }

    /// Draws `batch` items with replacement. The caller consults the rate limiter first.
    /// O(batch · (obs_dim + log capacity)).
    pub fn sample(&mut self, batch: usize) -> Result<SampledItems, ReplayError> {
        if batch == 0 {
            return Err(ReplayError::CannotSample(
                "batch size must be at least 1".into(),
            ));
        }
        if self.size == 0 {
            return Err(ReplayError::CannotSample("the table is empty".into()));
        }
        let d = self.cfg.obs_dim;
        let ad = self.cfg.action_dim;
        let n = self.size;
        let oldest = self.next_key - n;
        let mut out = Transitions::new(d, self.cfg.actions());
        out.obs.reserve(batch * d);
        out.next_obs.reserve(batch * d);
        let mut keys = Vec::with_capacity(batch);
        let mut probability = Vec::with_capacity(batch);
        for _ in 0..batch {
            let u = self.uniform();
            let (key, p) = match &self.priorities {
                None => (oldest + ((u * n as f64) as u64).min(n - 1), 1.0 / n as f64),
                Some(tree) => {
                    let total = tree.total();
                    let slot = tree.find(u * total) as u64;
                    // The live key stored in `slot`: live keys span fewer than `capacity`
                    // consecutive values, so exactly one is congruent to the slot.
                    let cap = self.cfg.capacity as u64;
                    let key = oldest + (slot + cap - oldest % cap) % cap;
                    (key, tree.get(slot as usize) / total)
                }
            };
            let slot = self.slot(key);
            out.obs
                .extend_from_slice(&self.obs[slot * d..(slot + 1) * d]);
            out.next_obs
                .extend_from_slice(&self.next_obs[slot * d..(slot + 1) * d]);
            if ad == 0 {
                out.action.push(self.action[slot]);
            } else {
                out.continuous_action
                    .extend_from_slice(&self.continuous_action[slot * ad..(slot + 1) * ad]);
            }
            out.reward.push(self.reward[slot]);
            let f = self.flags[slot];
            out.terminated.push(f & 1 != 0);
            out.truncated.push(f & 2 != 0);
            let steps = u32::from(f >> 2) + 1;
            if steps != 1 || !out.steps.is_empty() {
                // The first multi-step row gives the rows before it their count of 1.
                out.steps.resize(out.reward.len() - 1, 1);
                out.steps.push(steps);
            }
            out.policy_version = out.policy_version.max(self.policy_version[slot]);
            keys.push(key);
            probability.push(p);
        }
        let weight = match self.cfg.sampler {
            SamplerConfig::Uniform => vec![1.0; batch],
            SamplerConfig::Prioritized { beta, .. } => {
                let raw: Vec<f64> = probability
                    .iter()
                    .map(|p| (n as f64 * p).powf(-beta))
                    .collect();
                let max = raw.iter().copied().fold(0.0, f64::max);
                raw.iter().map(|w| (w / max) as f32).collect()
            }
        };
        self.limiter.record_sample(batch as u64);
        Ok(SampledItems {
            transitions: out,
            keys,
            probability,
            weight,
        })
    }

    /// Sets new priorities by key; keys no longer live are counted as missing, not errors. All
    /// priorities are checked before any is applied. Returns (updated, missing).
    /// O(keys · log capacity); a no-op for the uniform sampler.
    pub fn update_priorities(
        &mut self,
        keys: &[u64],
        priorities: &[f64],
    ) -> Result<(u32, u32), ReplayError> {
        self.update_priorities_from(0, keys, priorities)
    }

    /// [`update_priorities`](Self::update_priorities) for keys drawn from incarnation `epoch`
    /// (0: any): from another incarnation every key is counted missing and nothing changes.
    pub fn update_priorities_from(
        &mut self,
        epoch: u64,
        keys: &[u64],
        priorities: &[f64],
    ) -> Result<(u32, u32), ReplayError> {
        if keys.len() != priorities.len() {
            return Err(ReplayError::InvalidPriorities(format!(
                "{} keys but {} priorities",
                keys.len(),
                priorities.len()
            )));
        }
        if let Some(p) = priorities.iter().find(|p| !(p.is_finite() && **p >= 0.0)) {
            return Err(ReplayError::InvalidPriorities(format!(
                "priority {p} is not finite and >= 0"
            )));
        }
        if epoch != 0 && epoch != self.epoch {
            return Ok((0, keys.len() as u32));
        }
        let (mut updated, mut missing) = (0, 0);
        for (&key, &p) in keys.iter().zip(priorities) {
            if !self.live(key) {
                missing += 1;
                continue;
            }
            self.max_priority = self.max_priority.max(p);
            let slot = self.slot(key);
            let leaf = self.cfg.sampler_leaf(p);
            if let Some(tree) = &mut self.priorities {
                tree.set(slot, leaf);
            }
            updated += 1;
        }
        Ok((updated, missing))
    }

    /// Counters and limiter state. O(1).
    pub fn info(&self) -> TableInfo {
        let (inserted_total, sampled_total) = self.limiter.counts();
        TableInfo {
            size: self.size,
            capacity: self.cfg.capacity as u64,
            obs_dim: self.cfg.obs_dim as u32,
            actions: self.cfg.actions(),
            sampler: self.cfg.sampler.name(),
            inserted_total,
            sampled_total,
            removed_total: self.removed_total,
            rejected_batches: self.rejected_batches,
            next_key: self.next_key,
            rate_limiter: self.limiter.state(self.size),
        }
    }
}

impl TableConfig {
    /// The sum-tree leaf value of priority `p`: (p + eps)^α.
    pub(crate) fn sampler_leaf(&self, p: f64) -> f64 {
        match self.sampler {
            SamplerConfig::Uniform => 0.0,
            SamplerConfig::Prioritized { alpha, eps, .. } => (p + eps).powf(alpha),
        }
    }
}
