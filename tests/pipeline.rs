//! The whole training pipeline over real gRPC on 127.0.0.1:0, with networks small enough to
//! run in seconds: transitions reach the replay server, the learner's policy version advances,
//! actors adopt new weights and report episodes, checkpoints are written, and a resumed
//! learner continues from its update count and policy version; with two prioritized shards,
//! every batch's TD errors go back to the shard it came from as the items' new priorities.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use buoy_actor::{ActorConfig, ActorSummary};
use buoy_learner::eval::EvalConfig;
use buoy_learner::{LearnerConfig, LearnerRun, LearnerSummary, SacConfig};
use buoy_net::channel::ChannelOptions;
use buoy_replay::server::{ServerOptions, serve};
use buoy_replay::service::{ReplayService, ServiceConfig};
use buoy_replay::{RateLimiterConfig, ReplayTable, SamplerConfig, TableConfig};
use buoy_replay_client::{ClientOptions, ReplayClient};
use buoy_sim::EnvConfig;
use tokio::net::TcpListener;
use tokio::sync::watch;

fn stop_future(rx: &watch::Receiver<bool>) -> impl Future<Output = ()> + Send + 'static {
    let mut rx = rx.clone();
    async move {
        let _ = rx.wait_for(|s| *s).await.map(|_| ());
    }
}

struct Replay {
    url: String,
    stop: watch::Sender<bool>,
    task: tokio::task::JoinHandle<Result<(), buoy_replay::ReplayError>>,
}

/// A replay server allowing `per_step` updates per environment step (a batch of `batch`).
async fn start_replay(batch: usize, per_step: f64, sampler: SamplerConfig) -> Replay {
    let table = ReplayTable::new(TableConfig {
        capacity: 100_000,
        obs_dim: buoy_sim::OBS_DIM,
        num_actions: 5,
        action_dim: 0,
        max_batch_rows: 4096,
        sampler,
        rate_limiter: RateLimiterConfig {
            min_size: 64,
            samples_per_insert: Some(batch as f64 * per_step),
            error_buffer: batch as f64 * per_step * 256.0,
        },
        seed: 3,
    })
    .expect("table");
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let url = format!("http://{}", listener.local_addr().expect("addr"));
    let (stop, rx) = watch::channel(false);
    let task = tokio::spawn(serve(
        ReplayService::new(table, ServiceConfig::default()),
        listener,
        ServerOptions::default(),
        stop_future(&rx),
    ));
    Replay { url, stop, task }
}

fn learner_run(
    run_dir: &Path,
    replay: &[String],
    max_updates: u64,
    resume: Option<PathBuf>,
) -> LearnerRun {
    LearnerRun {
        learner: LearnerConfig {
            replay: replay.to_vec(),
            prefetch: 4,
            publish_every: 10,
            log_every: 50,
            eval_every: 100,
            checkpoint_every: 100,
            keep_checkpoints: 2,
            max_updates: Some(max_updates),
            eval: EvalConfig {
                episodes: 1,
                seed: 7,
                ..EvalConfig::default()
            },
            ..LearnerConfig::default()
        },
        sac: SacConfig {
            batch_size: 32,
            hidden: vec![32, 32],
            lr: 1e-3,
            ..SacConfig::default()
        },
        env: Arc::new(EnvConfig::default()),
        run_dir: run_dir.to_path_buf(),
        resume,
        lockstep: None,
        config_toml: "# test\n".into(),
        net: ChannelOptions::default(),
        tls: None,
    }
}

async fn start_actors(
    replay: &[String],
    learner: &str,
    stop: &watch::Receiver<bool>,
) -> Vec<tokio::task::JoinHandle<Result<ActorSummary, buoy_actor::ActorError>>> {
    (0..2u64)
        .map(|k| {
            let cfg = ActorConfig {
                actor_id: k,
                envs: 4,
                env: if k == 0 { "env2" } else { "env1" }.into(),
                replay: replay.to_vec(),
                learner: learner.to_string(),
                insert_rows: 16,
                report_every_ms: 100,
                ..ActorConfig::default()
            };
            tokio::spawn(buoy_actor::run(
                cfg,
                Arc::new(EnvConfig::default()),
                ChannelOptions::default(),
                stop_future(stop),
            ))
        })
        .collect()
}

/// One learner run with two actors; returns the learner's and the actors' summaries.
async fn train_once(
    replay: &[String],
    run_dir: &Path,
    max_updates: u64,
    resume: Option<PathBuf>,
) -> (LearnerSummary, Vec<ActorSummary>) {
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let learner_url = format!("http://{}", listener.local_addr().expect("addr"));
    let metrics = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let metrics_addr = metrics.local_addr().expect("addr");
    let (_learner_stop, learner_rx) = watch::channel(false);
    let learner = tokio::spawn(buoy_learner::run(
        learner_run(run_dir, replay, max_updates, resume),
        listener,
        Some(metrics),
        stop_future(&learner_rx),
    ));
    // Prometheus text appears once the first scalars are logged.
    let scrape = tokio::spawn(async move {
        loop {
            if let Ok(mut conn) = tokio::net::TcpStream::connect(metrics_addr).await {
                use tokio::io::{AsyncReadExt, AsyncWriteExt};
                let _ = conn
                    .write_all(b"GET /metrics HTTP/1.0\r\nHost: x\r\n\r\n")
                    .await;
                let mut text = String::new();
                let _ = conn.read_to_string(&mut text).await;
                if text.contains("buoy_learner_loss_q1 ") {
                    return text;
                }
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let (actor_stop, actor_rx) = watch::channel(false);
    let actors = start_actors(replay, &learner_url, &actor_rx).await;
    let text = tokio::time::timeout(Duration::from_secs(60), scrape)
        .await
        .expect("metrics served")
        .expect("scrape task");
    assert!(text.contains("# TYPE buoy_learner_alpha gauge"), "{text}");
    assert!(
        text.contains("# TYPE buoy_learner_progress_env_steps_total counter"),
        "{text}"
    );
    assert!(text.contains("# HELP buoy_learner_loss_q1 "), "{text}");
    let summary = learner.await.expect("learner task").expect("learner run");
    let _ = actor_stop.send(true);
    let mut out = Vec::new();
    for a in actors {
        out.push(a.await.expect("actor task").expect("actor run"));
    }
    (summary, out)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn actors_learner_and_replay_train_checkpoint_and_resume() {
    tokio::time::timeout(Duration::from_secs(240), async {
        let dir = std::env::temp_dir().join(format!("buoy-pipeline-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        // A fiftieth of an update per environment step: 300 updates need ≈ 15,000 steps, so
        // the first episodes (100 steps of 8 environments) end, and are reported, early in the
        // run however fast the learner is.
        let replay = start_replay(32, 0.02, SamplerConfig::Uniform).await;
        let urls = [replay.url.clone()];

        let (first, actors) = train_once(&urls, &dir, 300, None).await;
        assert_eq!(first.sampler, "uniform");
        assert_eq!(first.priority_updates, 0);
        assert_eq!(first.updates, 300);
        assert_eq!(
            first.stop_reason,
            buoy_base::StopReason::MaxUpdates { limit: 300 }
        );
        // Published at start, every 10 updates, and before checkpoints/best copies.
        assert!(
            first.policy_version >= 31,
            "version {}",
            first.policy_version
        );
        for a in &actors {
            assert!(a.inserted > 0, "{a:?}");
            assert!(a.policy_updates >= 2, "actor adopted new weights: {a:?}");
            assert!(a.policy_version > 1, "{a:?}");
        }
        assert!(first.env_steps > 0 && first.episodes > 0, "{first:?}");
        let eval = first.final_eval.as_ref().expect("evaluated");
        assert!(eval.path1_error.is_finite() && eval.path2_error.is_finite());

        // Transitions arrived: the replay counted what the actors had acknowledged.
        let client = ReplayClient::new(&ClientOptions {
            endpoints: vec![replay.url.clone()],
            ..ClientOptions::default()
        })
        .expect("client");
        let info = client.info(0).await.expect("info");
        let acked: u64 = actors.iter().map(|a| a.inserted).sum();
        assert!(
            info.inserted_total >= acked && acked > 0,
            "{info:?} vs {acked}"
        );
        assert!(info.sampled_total >= 300 * 32, "{info:?}");

        // Checkpoints: `latest` names the final one, with the counters.
        let ckpt = first.checkpoint.clone().expect("checkpoint written");
        assert!(ckpt.ends_with("update-000000000300"), "{ckpt:?}");
        let (_, saved) = buoy_learner::checkpoint::load(&dir).expect("load");
        assert_eq!(saved.state.updates, 300);
        assert_eq!(saved.state.policy_version, first.policy_version);
        assert!(dir.join("checkpoints/best/policy.safetensors").is_file());
        assert!(dir.join("metrics.csv").is_file());
        let csv = std::fs::read_to_string(dir.join("metrics.csv")).expect("csv");
        assert!(csv.contains(",loss/q1,") && csv.contains(",eval/path1_error,"));
        // The reward's parts, from the actors' episodes and from the evaluator: the rope
        // penalty is negative in every episode.
        let values = |tag: &str| -> Vec<f64> {
            csv.lines()
                .filter(|l| l.split(',').nth(2) == Some(tag))
                .filter_map(|l| l.split(',').nth(3)?.parse().ok())
                .collect()
        };
        for tag in ["train/return_rope", "eval/env2_return_rope"] {
            let v = values(tag);
            assert!(!v.is_empty() && v.iter().all(|x| *x < 0.0), "{tag}: {v:?}");
        }
        assert!(
            !values("train/return_base").is_empty() && !values("eval/env1_return_bonus").is_empty()
        );

        // Resume: the update count and the policy version continue from the checkpoint.
        let (second, actors) = train_once(&urls, &dir, 400, Some(dir.clone())).await;
        assert_eq!(second.updates, 400);
        assert!(
            second.policy_version > first.policy_version,
            "{} -> {}",
            first.policy_version,
            second.policy_version
        );
        // The step count resumes from the checkpoint rather than from zero. It need not grow:
        // the replay's rate limiter may hold enough slack from the first run for all 100 new
        // updates to finish before an actor's first 100 ms report reaches the learner.
        assert!(
            second.env_steps >= first.env_steps,
            "{} -> {}",
            first.env_steps,
            second.env_steps
        );
        for a in &actors {
            assert!(a.policy_version > first.policy_version, "{a:?}");
        }
        let (_, saved) = buoy_learner::checkpoint::load(&dir).expect("load");
        assert_eq!(saved.state.updates, 400);

        let _ = replay.stop.send(true);
        replay.task.await.expect("replay task").expect("replay");
        let _ = std::fs::remove_dir_all(&dir);
    })
    .await
    .expect("pipeline finished in time");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_learner_on_two_prioritized_shards_sends_each_batchs_td_errors_to_its_shard() {
    tokio::time::timeout(Duration::from_secs(180), async {
        let dir = std::env::temp_dir().join(format!("buoy-pipeline-per-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let shards = [
            start_replay(32, 0.25, SamplerConfig::prioritized(0.6, 0.4)).await,
            start_replay(32, 0.25, SamplerConfig::prioritized(0.6, 0.4)).await,
        ];
        let urls: Vec<String> = shards.iter().map(|r| r.url.clone()).collect();

        let (summary, actors) = train_once(&urls, &dir, 200, None).await;
        assert_eq!(summary.updates, 200);
        assert_eq!(summary.sampler, "prioritized");
        // Every trained row's TD error was either set as its item's priority, skipped as
        // missing or dropped; with a roomy queue and tables that replace nothing, all are set.
        let rows = 200 * 32;
        assert_eq!(
            summary.priority_updates + summary.priority_missing + summary.priority_dropped,
            rows,
            "{summary:?}"
        );
        assert_eq!(summary.priority_missing, 0, "{summary:?}");
        assert!(summary.priority_updates >= rows * 9 / 10, "{summary:?}");
        assert!(actors.iter().all(|a| a.inserted > 0), "{actors:?}");
        let csv = std::fs::read_to_string(dir.join("metrics.csv")).expect("csv");
        assert!(csv.contains(",replay/priority_updates,") && csv.contains(",replay/beta,"));

        // Both shards hold TD-error priorities now: their draws are no longer equally likely
        // (every item inserted but never trained on carries the same initial priority).
        let client = ReplayClient::new(&ClientOptions {
            endpoints: urls.clone(),
            ..ClientOptions::default()
        })
        .expect("client");
        let mut stream = client
            .sample_stream(64, 1, Duration::from_secs(5))
            .await
            .expect("stream");
        let mut spread = [None::<f64>; 2];
        while spread.iter().any(Option::is_none) {
            let b = stream.next().await.expect("a batch").expect("sampled");
            assert!(b.prioritized && b.table_epoch != 0, "{:?}", b.table_epoch);
            let (lo, hi) = b
                .probability
                .iter()
                .fold((f64::MAX, 0.0f64), |(lo, hi), &p| (lo.min(p), hi.max(p)));
            spread[b.shard] = Some(hi / lo);
        }
        for (shard, ratio) in spread.iter().enumerate() {
            let ratio = ratio.expect("sampled");
            assert!(
                ratio > 1.5,
                "shard {shard}: max/min draw probability {ratio}"
            );
        }
        drop(stream);
        for r in shards {
            let _ = r.stop.send(true);
            r.task.await.expect("replay task").expect("replay");
        }
        let _ = std::fs::remove_dir_all(&dir);
    })
    .await
    .expect("prioritized pipeline finished in time");
}
