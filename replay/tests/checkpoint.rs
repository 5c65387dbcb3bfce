//! Checkpoint files: an exact round trip, and refusal of corrupt or mismatched files.

use std::path::PathBuf;

use buoy_proto::Transitions;
use buoy_replay::{RateLimiterConfig, ReplayError, ReplayTable, SamplerConfig, TableConfig};

fn cfg(capacity: usize, sampler: SamplerConfig) -> TableConfig {
    TableConfig {
        capacity,
        obs_dim: 4,
        num_actions: 5,
        action_dim: 0,
        max_batch_rows: 1024,
        sampler,
        rate_limiter: RateLimiterConfig {
            min_size: 1,
            samples_per_insert: Some(2.0),
            error_buffer: 500.0,
        },
        seed: 1,
    }
}

fn batch(from: usize, n: usize) -> Transitions {
    let mut t = Transitions::with_obs_dim(4);
    for i in from..from + n {
        let f = i as f32 * 0.5;
        t.push(
            &[f, -f, 1.0, 2.0],
            (i % 5) as u32,
            f,
            &[f, f, f, f],
            i % 7 == 0,
            i % 9 == 0,
        );
    }
    t.policy_version = from as u64;
    t
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("buoy-replay-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

const PRIO: SamplerConfig = SamplerConfig::Prioritized {
    alpha: 0.7,
    beta: 0.5,
    eps: 1e-6,
};

/// A table that has wrapped around, sampled, had priorities updated and refused a batch.
fn used_table(sampler: SamplerConfig) -> ReplayTable {
    let mut t = ReplayTable::new(cfg(50, sampler)).expect("valid");
    for b in 0..8 {
        t.insert(&batch(b * 10, 10)).expect("valid");
    }
    t.sample(64).expect("samples");
    t.update_priorities(&[40, 41, 79], &[3.0, 0.5, 7.0])
        .expect("valid");
    let mut bad = batch(0, 2);
    bad.reward[1] = f32::NAN;
    assert!(t.insert(&bad).is_err());
    t
}

#[test]
fn restore_gives_identical_contents_and_counters() {
    for (name, sampler) in [
        ("uniform.ckpt", SamplerConfig::Uniform),
        ("prio.ckpt", PRIO),
    ] {
        let t = used_table(sampler);
        let path = temp(name);
        let stats = t.write_checkpoint(&path).expect("written");
        assert_eq!(stats.items, 50);
        assert_eq!(stats.bytes, std::fs::metadata(&path).expect("exists").len());
        assert!(
            !path.with_extension("ckpt.tmp").exists(),
            "the temp file was renamed away"
        );
        let r = ReplayTable::restore(cfg(50, sampler), &path).expect("restores");
        assert_eq!(r.info(), t.info(), "{name}: counters and limiter state");
        // Byte-identical re-serialisation: every item, flag, version and priority survived.
        let again = temp(&format!("again-{name}"));
        r.write_checkpoint(&again).expect("written");
        assert_eq!(
            std::fs::read(&again).expect("read"),
            std::fs::read(&path).expect("read")
        );
    }
}

#[test]
fn restore_into_a_larger_table_keeps_keys_and_rows() {
    let t = used_table(SamplerConfig::Uniform);
    let path = temp("grow.ckpt");
    t.write_checkpoint(&path).expect("written");
    let mut r = ReplayTable::restore(cfg(200, SamplerConfig::Uniform), &path).expect("restores");
    assert_eq!(r.size(), 50);
    let s = r.sample(300).expect("samples");
    for (row, &key) in s.keys.iter().enumerate() {
        assert!((30..80).contains(&key));
        assert_eq!(
            s.transitions.obs[row * 4],
            key as f32 * 0.5,
            "row of key {key}"
        );
    }
    let next = r.insert(&batch(80, 1)).expect("valid");
    assert_eq!(
        next.first_key, 80,
        "keys continue where the checkpoint left off"
    );
}

fn refusal(path: &std::path::Path, c: TableConfig) -> String {
    match ReplayTable::restore(c, path) {
        Err(ReplayError::Checkpoint { reason, .. }) => reason,
        other => panic!("expected a refusal, got {:?}", other.map(|t| t.info())),
    }
}

#[test]
fn truncated_flipped_and_mismatched_files_are_refused() {
    let t = used_table(PRIO);
    let path = temp("good.ckpt");
    t.write_checkpoint(&path).expect("written");
    let bytes = std::fs::read(&path).expect("read");

    let cut = temp("cut.ckpt");
    for keep in [0, 10, 90, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(&cut, &bytes[..keep]).expect("write");
        let why = refusal(&cut, cfg(50, PRIO));
        assert!(
            why.contains("truncated") || why.contains("checksum") || why.contains("magic"),
            "{keep}: {why}"
        );
    }
    let flipped = temp("flip.ckpt");
    for at in [20, 100, bytes.len() / 2, bytes.len() - 2] {
        let mut b = bytes.clone();
        b[at] ^= 0x10;
        std::fs::write(&flipped, &b).expect("write");
        assert!(
            refusal(&flipped, cfg(50, PRIO)).contains("checksum"),
            "bit flip at {at}"
        );
    }
    let wrong_dim = TableConfig {
        obs_dim: 5,
        ..cfg(50, PRIO)
    };
    assert!(refusal(&path, wrong_dim).contains("obs_dim"));
    assert!(refusal(&path, cfg(10, PRIO)).contains("capacity"));
    let other = temp("other.ckpt");
    std::fs::write(&other, vec![7u8; 200]).expect("write");
    assert!(refusal(&other, cfg(50, PRIO)).contains("magic"));
    assert!(matches!(
        ReplayTable::restore(cfg(50, PRIO), &temp("missing.ckpt")),
        Err(ReplayError::Io { .. })
    ));
}

#[test]
fn n_step_counts_survive_a_checkpoint() {
    let mut t = ReplayTable::new(cfg(50, SamplerConfig::Uniform)).expect("valid");
    let mut b = batch(0, 20);
    b.steps = (0..20).map(|i| 1 + i % 64).collect();
    t.insert(&b).expect("valid");
    let path = temp("steps.ckpt");
    t.write_checkpoint(&path).expect("written");
    let mut r = ReplayTable::restore(cfg(50, SamplerConfig::Uniform), &path).expect("restores");
    let s = r.sample(200).expect("samples");
    for (row, &key) in s.keys.iter().enumerate() {
        assert_eq!(s.transitions.steps[row], 1 + key as u32 % 64, "key {key}");
        assert_eq!(s.transitions.terminated[row], key % 7 == 0);
        assert_eq!(s.transitions.truncated[row], key % 9 == 0);
    }
}

#[test]
fn inserts_during_a_streamed_checkpoint_are_in_it_whole_or_not_at_all() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};
    // Every value of a row names its key, so a torn row (parts of two) cannot go unnoticed.
    let row = |k: u64| {
        let mut t = Transitions::with_obs_dim(4);
        let f = k as f32;
        t.push(
            &[f, f + 0.25, f + 0.5, f + 0.75],
            (k % 5) as u32,
            f,
            &[-f; 4],
            false,
            false,
        );
        t.policy_version = k;
        t
    };
    let capacity = 120_000;
    let table = Arc::new(Mutex::new(
        ReplayTable::new(TableConfig {
            rate_limiter: RateLimiterConfig::default(),
            ..cfg(capacity, SamplerConfig::Uniform)
        })
        .expect("valid"),
    ));
    for k in 0..capacity as u64 {
        table.lock().expect("lock").insert(&row(k)).expect("valid");
    }
    let stop = Arc::new(AtomicBool::new(false));
    let writer = {
        let (table, stop) = (table.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut k = capacity as u64;
            while !stop.load(Ordering::Relaxed) {
                table.lock().expect("lock").insert(&row(k)).expect("valid");
                k += 1;
            }
            k
        })
    };
    for round in 0..4 {
        let path = temp(&format!("streamed-{round}.ckpt"));
        let before = table.lock().expect("lock").info().next_key;
        let stats = buoy_replay::write_streaming(&table, &path).expect("written");
        let after = table.lock().expect("lock").info().next_key;
        let r =
            ReplayTable::restore(cfg(capacity, SamplerConfig::Uniform), &path).expect("restores");
        let next = r.info().next_key;
        assert!(
            (before..=after).contains(&next),
            "the run ends where the write began"
        );
        assert_eq!(r.size(), stats.items);
        let mut r = r;
        let s = r.sample(20_000).expect("samples");
        for (i, &k) in s.keys.iter().enumerate() {
            let f = k as f32;
            let t = &s.transitions;
            assert_eq!(
                &t.obs[4 * i..4 * i + 4],
                &[f, f + 0.25, f + 0.5, f + 0.75],
                "key {k}"
            );
            assert_eq!(&t.next_obs[4 * i..4 * i + 4], &[-f; 4], "key {k}");
            assert_eq!((t.reward[i], t.action[i]), (f, (k % 5) as u32), "key {k}");
        }
    }
    stop.store(true, Ordering::Relaxed);
    let inserted = writer.join().expect("writer");
    assert!(
        inserted > capacity as u64,
        "inserts went on during the checkpoints"
    );
}
