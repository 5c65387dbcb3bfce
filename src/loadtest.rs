//! `buoy loadtest`: the local multi-process topology (`buoy cluster local`) under full load —
//! no rate limiter, actors stepping and inserting as fast as they can, the learner sampling as
//! fast as it trains — measured from outside: transitions/s into replay, samples/s out,
//! learner updates/s, publish-to-adoption latency, RPC errors and each process's peak RSS.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::Context;
use buoy_proto::wire;
use serde::Serialize;

use crate::cli::LoadtestArgs;
use crate::cluster::{Local, LocalOptions};
use crate::usage;

/// Resident set size now and at its peak (bytes).
fn rss(pid: u32) -> Option<(u64, u64)> {
    Some((
        crate::bench::proc_status_bytes(pid, "VmRSS:")?,
        crate::bench::proc_status_bytes(pid, "VmHWM:")?,
    ))
}

#[derive(Debug, Default, Serialize)]
struct ProcessMemory {
    /// Peak RSS over the run (VmHWM), bytes.
    peak_rss_bytes: u64,
    /// RSS at the first and last quarter marks and at the end, bytes.
    rss_bytes_at_quarters: Vec<u64>,
}

#[derive(Debug, Serialize)]
struct LoadtestReport {
    bench: &'static str,
    actors: usize,
    replay_shards: usize,
    seconds: f64,
    replay_capacity: u64,
    transitions_in_per_s: f64,
    samples_out_per_s: f64,
    learner_updates_per_s: f64,
    env_steps_per_s: f64,
    policy_versions: u64,
    adoptions: u64,
    adoption_latency_p50_ms: f64,
    adoption_latency_p99_ms: f64,
    replay_rejected_batches: u64,
    actor_rpc_errors: u64,
    replay_items_at_end: u64,
    memory: BTreeMap<String, ProcessMemory>,
}

async fn replay_info(url: &str) -> anyhow::Result<wire::InfoResponse> {
    crate::probe::replay_info(url, None, Duration::from_secs(5)).await
}

async fn learner_status(url: &str) -> anyhow::Result<wire::LearnerStatus> {
    crate::probe::learner_status(url, None, Duration::from_secs(5)).await
}

/// Totals across the shards: (inserted, sampled, rejected batches, size, capacity).
async fn replay_totals(urls: &[String]) -> anyhow::Result<(u64, u64, u64, u64, u64)> {
    let mut t = (0, 0, 0, 0, 0);
    for u in urls {
        let i = replay_info(u).await?;
        t.0 += i.inserted_total;
        t.1 += i.sampled_total;
        t.2 += i.rejected_batches;
        t.3 += i.size;
        t.4 += i.capacity;
    }
    Ok(t)
}

/// Runs `buoy loadtest`.
pub fn run(args: &LoadtestArgs) -> anyhow::Result<()> {
    if !(args.seconds.is_finite() && args.seconds >= 1.0 && args.seconds <= 3600.0) {
        return Err(usage(format!(
            "--seconds must be in [1, 3600], got {}",
            args.seconds
        )));
    }
    let dir = args.run_dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("buoy-loadtest-{}", std::process::id()))
    });
    let _ = std::fs::remove_dir_all(&dir);
    let config = dir.join("loadtest.toml");
    std::fs::create_dir_all(&dir)?;
    // Full load: no samples-per-insert ratio; the replay fills to its capacity and then
    // replaces its oldest items, so its memory must level off.
    std::fs::write(
        &config,
        format!(
            "[replay]\ncapacity = {}\n\n[replay.rate_limiter]\nmin_size = 1000\n\n\
             [learner]\ncheckpoint_every = 1000000000\neval_every = 1000000000\n\n[actor]\nenvs = {}\n",
            args.capacity, args.envs_per_actor
        ),
    )?;
    let opts = LocalOptions {
        exe: std::env::current_exe().context("cannot find the buoy binary")?,
        config: Some(config),
        dir: dir.clone(),
        actors: usize::from(args.actors),
        replay_shards: usize::from(args.replay_shards),
        learner_args: Vec::new(),
        actor_args: Vec::new(),
        ready_timeout: Duration::from_secs(60),
    };
    let mut local = Local::start(opts)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (rurls, lurl) = (local.replay_urls(), local.learner_url());
    // Warm up until learning has started, so the window measures the steady state.
    let warm = Instant::now();
    loop {
        let s = rt.block_on(learner_status(&lurl))?;
        if s.updates > 0 {
            break;
        }
        if warm.elapsed() > Duration::from_secs(60) {
            anyhow::bail!("the learner did not start training within 60 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let r0 = rt.block_on(replay_totals(&rurls))?;
    let l0 = rt.block_on(learner_status(&lurl))?;
    let start = Instant::now();
    let total = Duration::from_secs_f64(args.seconds);
    let mut memory: BTreeMap<String, ProcessMemory> = BTreeMap::new();
    let mut next_quarter = 1;
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    while start.elapsed() < total {
        std::thread::sleep(Duration::from_millis(250).min(total.saturating_sub(start.elapsed())));
        let frac = start.elapsed().as_secs_f64() / total.as_secs_f64();
        if frac * 4.0 >= f64::from(next_quarter) || start.elapsed() >= total {
            next_quarter += 1;
            for p in local.all() {
                if let Some((now, _)) = rss(p.child.id()) {
                    memory
                        .entry(p.name.clone())
                        .or_default()
                        .rss_bytes_at_quarters
                        .push(now);
                }
            }
        }
        if tty {
            eprint!("\rloadtest: {:>3.0} %\x1b[K", 100.0 * frac.min(1.0));
        }
    }
    if tty {
        eprintln!();
    }
    let wall = start.elapsed().as_secs_f64();
    let r1 = rt.block_on(replay_totals(&rurls))?;
    let l1 = rt.block_on(learner_status(&lurl))?;
    for p in local.all() {
        if let Some((_, peak)) = rss(p.child.id()) {
            memory.entry(p.name.clone()).or_default().peak_rss_bytes = peak;
        }
    }
    // Close this process's connections before stopping the servers.
    drop(rt);
    local.stop(Duration::from_secs(30));
    let mut actor_rpc_errors = 0;
    for k in 0..usize::from(args.actors) {
        let out = std::fs::read_to_string(dir.join("logs").join(format!("actor-{k}.stdout")))
            .unwrap_or_default();
        if let Some(v) = out
            .lines()
            .last()
            .and_then(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        {
            actor_rpc_errors += v["rpc_errors"].as_u64().unwrap_or(0);
        }
    }
    let report = LoadtestReport {
        bench: "loadtest",
        actors: usize::from(args.actors),
        replay_shards: usize::from(args.replay_shards),
        seconds: wall,
        replay_capacity: r1.4,
        transitions_in_per_s: (r1.0 - r0.0) as f64 / wall,
        samples_out_per_s: (r1.1 - r0.1) as f64 / wall,
        learner_updates_per_s: (l1.updates - l0.updates) as f64 / wall,
        env_steps_per_s: (l1.env_steps - l0.env_steps) as f64 / wall,
        policy_versions: l1.policy_version - l0.policy_version,
        adoptions: l1.adoptions - l0.adoptions,
        adoption_latency_p50_ms: l1.adoption_latency_p50_ms,
        adoption_latency_p99_ms: l1.adoption_latency_p99_ms,
        replay_rejected_batches: r1.2,
        actor_rpc_errors,
        replay_items_at_end: r1.3,
        memory,
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        let r = &report;
        println!(
            "{} actors, {} replay shard(s), {:.1} s under full load:",
            r.actors, r.replay_shards, r.seconds
        );
        println!(
            "  into replay   {:>10.0} transitions/s   ({} of {} items held at the end)",
            r.transitions_in_per_s, r.replay_items_at_end, r.replay_capacity
        );
        println!("  out of replay {:>10.0} samples/s", r.samples_out_per_s);
        println!(
            "  learner       {:>10.1} updates/s, {} versions published",
            r.learner_updates_per_s, r.policy_versions
        );
        println!(
            "  weights       publish → adoption p50 {:.2} ms, p99 {:.2} ms ({} adoptions)",
            r.adoption_latency_p50_ms, r.adoption_latency_p99_ms, r.adoptions
        );
        println!(
            "  errors        {} rejected batches, {} actor RPC errors",
            r.replay_rejected_batches, r.actor_rpc_errors
        );
        for (name, m) in &r.memory {
            println!(
                "  {name:<12} peak RSS {:>7.1} MiB; RSS at quarters {:?} MiB",
                m.peak_rss_bytes as f64 / 1048576.0,
                m.rss_bytes_at_quarters
                    .iter()
                    .map(|b| (*b as f64 / 1048576.0 * 10.0).round() / 10.0)
                    .collect::<Vec<_>>()
            );
        }
    }
    Ok(())
}
