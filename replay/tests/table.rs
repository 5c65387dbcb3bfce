//! The replay table: exact contents, FIFO removal, prioritized frequencies and weights,
//! refused batches that leave no trace, priority updates.

use buoy_proto::Transitions;
use buoy_replay::{RateLimiterConfig, ReplayError, ReplayTable, SamplerConfig, TableConfig};

const D: usize = 3;

/// Row i: obs [i, i+0.25, -i], action i % 5, reward i / 2, next_obs [i+1, 0, 1], truncated
/// every 4th.
fn rows(from: usize, n: usize, version: u64) -> Transitions {
    let mut t = Transitions::with_obs_dim(D);
    for i in from..from + n {
        let f = i as f32;
        t.push(
            &[f, f + 0.25, -f],
            (i % 5) as u32,
            f / 2.0,
            &[f + 1.0, 0.0, 1.0],
            false,
            i % 4 == 3,
        );
    }
    t.policy_version = version;
    t
}

fn table(capacity: usize, sampler: SamplerConfig) -> ReplayTable {
    ReplayTable::new(TableConfig {
        capacity,
        obs_dim: D,
        num_actions: 5,
        action_dim: 0,
        max_batch_rows: 64,
        sampler,
        rate_limiter: RateLimiterConfig {
            min_size: 1,
            samples_per_insert: None,
            error_buffer: 1.0,
        },
        seed: 42,
    })
    .expect("valid config")
}

/// Every sampled row equals the row that was inserted under its key.
fn assert_rows_match_keys(s: &buoy_replay::SampledItems) {
    for (r, &key) in s.keys.iter().enumerate() {
        let i = key as f32;
        let t = &s.transitions;
        assert_eq!(
            &t.obs[r * D..(r + 1) * D],
            &[i, i + 0.25, -i],
            "obs of key {key}"
        );
        assert_eq!(&t.next_obs[r * D..(r + 1) * D], &[i + 1.0, 0.0, 1.0]);
        assert_eq!(t.action[r], (key % 5) as u32);
        assert_eq!(t.reward[r], i / 2.0);
        assert_eq!(t.truncated[r], key % 4 == 3);
        assert!(!t.terminated[r]);
    }
}

#[test]
fn sampled_rows_are_exactly_the_inserted_ones() {
    let mut t = table(100, SamplerConfig::Uniform);
    let a = t.insert(&rows(0, 10, 1)).expect("valid");
    assert_eq!((a.first_key, a.items, a.table_size), (0, 10, 10));
    let b = t.insert(&rows(10, 5, 2)).expect("valid");
    assert_eq!(b.first_key, 10);
    let s = t.sample(500).expect("samples");
    assert_eq!(s.keys.len(), 500);
    assert_rows_match_keys(&s);
    let mut seen: Vec<u64> = s.keys.clone();
    seen.sort_unstable();
    seen.dedup();
    assert_eq!(
        seen,
        (0..15).collect::<Vec<_>>(),
        "every item drawn at least once in 500 draws"
    );
    assert!(
        s.probability
            .iter()
            .all(|&p| (p - 1.0 / 15.0).abs() < 1e-12)
    );
    assert!(s.weight.iter().all(|&w| w == 1.0));
    assert_eq!(
        s.transitions.policy_version, 2,
        "the newest version in the batch"
    );
    let info = t.info();
    assert_eq!(
        (info.inserted_total, info.sampled_total, info.size),
        (15, 500, 15)
    );
}

#[test]
fn the_oldest_items_are_removed_first_at_capacity() {
    for sampler in [
        SamplerConfig::Uniform,
        SamplerConfig::Prioritized {
            alpha: 0.6,
            beta: 0.4,
            eps: 1e-6,
        },
    ] {
        let mut t = table(4, sampler);
        t.insert(&rows(0, 7, 0)).expect("valid");
        t.insert(&rows(7, 3, 0)).expect("valid");
        let info = t.info();
        assert_eq!((info.size, info.removed_total, info.next_key), (4, 6, 10));
        let s = t.sample(400).expect("samples");
        assert!(
            s.keys.iter().all(|k| (6..10).contains(k)),
            "only keys 6..10 are live: {:?}",
            s.keys
        );
        assert_rows_match_keys(&s);
    }
}

#[test]
fn prioritized_frequencies_follow_the_priorities_and_weights_match_the_formula() {
    let (alpha, beta) = (1.0, 0.5);
    let mut t = table(
        8,
        SamplerConfig::Prioritized {
            alpha,
            beta,
            eps: 1e-9,
        },
    );
    t.insert(&rows(0, 4, 0)).expect("valid");
    let (updated, missing) = t
        .update_priorities(&[0, 1, 2, 3, 99], &[1.0, 2.0, 3.0, 4.0, 5.0])
        .expect("valid");
    assert_eq!((updated, missing), (4, 1));
    let draws = 40_000;
    let s = t.sample(draws).expect("samples");
    assert_rows_match_keys(&s);
    let mut counts = [0usize; 4];
    for &k in &s.keys {
        counts[k as usize] += 1;
    }
    // Expected P = p / 10. With 40k draws the standard error is ≤ 0.0025; allow 4σ = 0.01.
    for (k, c) in counts.iter().enumerate() {
        let freq = *c as f64 / draws as f64;
        let want = (k + 1) as f64 / 10.0;
        assert!(
            (freq - want).abs() < 0.01,
            "key {k}: frequency {freq}, expected {want}"
        );
    }
    // Weights: (N·P)^-β normalised by the batch maximum (the least likely item, P = 0.1).
    let max_w = (4.0f64 * 0.1).powf(-beta);
    for (r, &k) in s.keys.iter().enumerate() {
        let p = (k + 1) as f64 / 10.0;
        assert!((s.probability[r] - p).abs() < 1e-6);
        let w = (4.0 * p).powf(-beta) / max_w;
        assert!(
            (f64::from(s.weight[r]) - w).abs() < 1e-6,
            "weight of key {k}"
        );
    }
}

#[test]
fn new_items_get_the_largest_priority_seen() {
    let mut t = table(
        8,
        SamplerConfig::Prioritized {
            alpha: 1.0,
            beta: 0.0,
            eps: 1e-9,
        },
    );
    t.insert(&rows(0, 2, 0)).expect("valid");
    t.update_priorities(&[0, 1], &[0.0, 9.0]).expect("valid");
    t.insert(&rows(2, 1, 0)).expect("valid");
    let s = t.sample(10_000).expect("samples");
    let zero = s.keys.iter().filter(|&&k| k == 0).count();
    let new = s.keys.iter().filter(|&&k| k == 2).count();
    assert_eq!(zero, 0, "priority 0 (plus eps) is practically never drawn");
    assert!(
        (new as f64 / 10_000.0 - 0.5).abs() < 0.03,
        "the new item ties the max: {new}"
    );
}

#[test]
fn a_malformed_batch_is_refused_whole_and_stores_nothing() {
    let mut t = table(16, SamplerConfig::Uniform);
    t.insert(&rows(0, 3, 0)).expect("valid");
    let mut bad = rows(3, 4, 0);
    bad.obs[7] = f32::NAN;
    assert!(matches!(t.insert(&bad), Err(ReplayError::InvalidBatch(_))));
    let mut bad = rows(3, 4, 0);
    bad.action[3] = 9;
    assert!(t.insert(&bad).is_err());
    assert!(t.insert(&rows(3, 65, 0)).is_err(), "over max_batch_rows");
    let info = t.info();
    assert_eq!(
        (
            info.size,
            info.next_key,
            info.inserted_total,
            info.rejected_batches
        ),
        (3, 3, 3, 3)
    );
    assert_eq!(
        t.insert(&rows(3, 1, 0)).expect("valid").first_key,
        3,
        "keys continue unbroken"
    );
}

#[test]
fn bad_priorities_are_refused_before_any_is_applied() {
    let mut t = table(
        8,
        SamplerConfig::Prioritized {
            alpha: 1.0,
            beta: 0.0,
            eps: 1e-9,
        },
    );
    t.insert(&rows(0, 2, 0)).expect("valid");
    assert!(t.update_priorities(&[0, 1], &[5.0, f64::NAN]).is_err());
    assert!(t.update_priorities(&[0], &[1.0, 2.0]).is_err());
    assert!(t.update_priorities(&[0], &[-1.0]).is_err());
    let s = t.sample(4000).expect("samples");
    let k0 = s.keys.iter().filter(|&&k| k == 0).count() as f64 / 4000.0;
    assert!((k0 - 0.5).abs() < 0.05, "priorities unchanged: {k0}");
}

#[test]
fn bad_configs_are_refused() {
    let base = TableConfig {
        capacity: 10,
        ..TableConfig::default()
    };
    assert!(
        ReplayTable::new(TableConfig {
            capacity: 0,
            ..base
        })
        .is_err()
    );
    assert!(ReplayTable::new(TableConfig { obs_dim: 0, ..base }).is_err());
    assert!(
        ReplayTable::new(base).is_err(),
        "default min_size 1000 exceeds capacity 10"
    );
    let prio = SamplerConfig::Prioritized {
        alpha: f64::NAN,
        beta: 0.4,
        eps: 1e-6,
    };
    let rl = RateLimiterConfig {
        min_size: 1,
        ..RateLimiterConfig::default()
    };
    assert!(
        ReplayTable::new(TableConfig {
            sampler: prio,
            rate_limiter: rl,
            ..base
        })
        .is_err()
    );
    assert!(
        ReplayTable::new(TableConfig {
            rate_limiter: rl,
            ..base
        })
        .is_ok()
    );
}

#[test]
fn sampling_waits_on_the_limiter_until_min_size() {
    let mut t = ReplayTable::new(TableConfig {
        capacity: 100,
        obs_dim: D,
        rate_limiter: RateLimiterConfig {
            min_size: 5,
            samples_per_insert: None,
            error_buffer: 1.0,
        },
        ..TableConfig::default()
    })
    .expect("valid");
    t.insert(&rows(0, 4, 0)).expect("valid");
    assert!(!t.can_sample());
    assert!(!t.info().rate_limiter.can_sample);
    t.insert(&rows(4, 1, 0)).expect("valid");
    assert!(t.can_sample());
    assert!(matches!(t.sample(0), Err(ReplayError::CannotSample(_))));
}

#[test]
fn n_step_counts_are_stored_and_sampled_with_their_rows() {
    let mut t = table(64, SamplerConfig::Uniform);
    let mut b = rows(0, 8, 1);
    b.steps = (0..8).map(|i| 1 + i % 4).collect();
    t.insert(&b).expect("valid");
    let s = t.sample(64).expect("samples");
    assert_rows_match_keys(&s);
    assert_eq!(s.transitions.steps.len(), 64);
    for (r, &key) in s.keys.iter().enumerate() {
        assert_eq!(s.transitions.steps[r], 1 + key as u32 % 4, "key {key}");
    }
    // A table of one-step rows samples no step counts at all.
    let mut t = table(64, SamplerConfig::Uniform);
    t.insert(&rows(0, 8, 1)).expect("valid");
    assert!(t.sample(16).expect("samples").transitions.steps.is_empty());
    let mut bad = rows(0, 2, 1);
    bad.steps = vec![2, 65];
    assert!(t.insert(&bad).is_err(), "more than 64 steps is refused");
}
