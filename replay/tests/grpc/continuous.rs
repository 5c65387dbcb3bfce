//! A table of continuous actions over real gRPC on 127.0.0.1:0: exact round trip, every bad
//! action refused with INVALID_ARGUMENT naming the problem and nothing stored, checkpoints that
//! record the action kind.

use std::time::Duration;

use buoy_proto::{ActionSpec, Transitions, wire};
use buoy_replay::service::{ReplayService, ServiceConfig};
use buoy_replay::{RateLimiterConfig, ReplayTable, SamplerConfig, TableConfig};
use tokio_stream::wrappers::TcpListenerStream;
use wire::replay_client::ReplayClient;

const D: usize = 3;

fn table_cfg(action_dim: usize) -> TableConfig {
    TableConfig {
        capacity: 1000,
        obs_dim: D,
        num_actions: 5,
        action_dim,
        max_batch_rows: 100,
        sampler: SamplerConfig::Uniform,
        rate_limiter: RateLimiterConfig {
            min_size: 1,
            samples_per_insert: None,
            error_buffer: 1.0,
        },
        seed: 3,
    }
}

fn rows(from: usize, n: usize) -> Transitions {
    let mut t = Transitions::new(D, ActionSpec::Continuous(2));
    for i in from..from + n {
        let th = i as f32 * 0.7;
        let a = [0.9 * th.cos(), 0.9 * th.sin()];
        t.push(&[i as f32; D], &a, 0.1, &[i as f32 + 1.0; D], false, false);
    }
    t
}

async fn serve() -> ReplayClient<tonic::transport::Channel> {
    let table = ReplayTable::new(table_cfg(2)).expect("valid");
    let svc = ReplayService::new(
        table,
        ServiceConfig {
            default_timeout: Duration::from_secs(5),
            ..Default::default()
        },
    );
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    tokio::spawn(
        tonic::transport::Server::builder()
            .add_service(wire::replay_server::ReplayServer::new(svc))
            .serve_with_incoming(TcpListenerStream::new(listener)),
    );
    ReplayClient::connect(format!("http://{addr}"))
        .await
        .expect("connect")
}

async fn insert(
    client: &mut ReplayClient<tonic::transport::Channel>,
    batch: wire::TransitionBatch,
) -> Result<Vec<wire::InsertAck>, tonic::Status> {
    let mut acks = client
        .insert(tokio_stream::iter(vec![batch]))
        .await?
        .into_inner();
    let mut out = Vec::new();
    while let Some(a) = acks.message().await? {
        out.push(a);
    }
    Ok(out)
}

#[tokio::test]
async fn continuous_actions_round_trip_and_bad_ones_are_refused_with_nothing_stored() {
    tokio::time::timeout(Duration::from_secs(20), async {
        let mut client = serve().await;
        insert(&mut client, wire::TransitionBatch::from(&rows(0, 6)))
            .await
            .expect("inserted");
        let info = client
            .info(wire::InfoRequest {})
            .await
            .expect("info")
            .into_inner();
        assert_eq!((info.action_dim, info.num_actions), (2, 0));

        let mut nan = rows(6, 3);
        nan.continuous_action[3] = f32::NAN;
        let mut inf = rows(6, 3);
        inf.continuous_action[0] = f32::INFINITY;
        let mut outside = rows(6, 3);
        outside.continuous_action[4] = 1.2;
        let mut three = Transitions::new(D, ActionSpec::Continuous(3));
        three.push(&[0.0; D], &[0.0; 3], 0.0, &[0.0; D], false, false);
        let mut discrete = Transitions::with_obs_dim(D);
        discrete.push(&[0.0; D], 1, 0.0, &[0.0; D], false, false);
        let mut short = wire::TransitionBatch::from(&rows(6, 3));
        short.continuous_action.truncate(20);
        let mut both = wire::TransitionBatch::from(&rows(6, 3));
        both.action = vec![1, 2, 3];
        let cases = [
            (
                wire::TransitionBatch::from(&nan),
                "non-finite value in `continuous_action` at row 1",
            ),
            (
                wire::TransitionBatch::from(&inf),
                "non-finite value in `continuous_action` at row 0",
            ),
            (wire::TransitionBatch::from(&outside), "row 2 has norm"),
            (wire::TransitionBatch::from(&three), "continuous (3 values)"),
            (
                wire::TransitionBatch::from(&discrete),
                "carries discrete actions",
            ),
            (short, "continuous_action"),
            (both, "column `action`"),
        ];
        for (bad, says) in cases {
            let err = insert(&mut client, bad).await.expect_err("refused");
            assert_eq!(
                err.code(),
                tonic::Code::InvalidArgument,
                "{}",
                err.message()
            );
            assert!(
                err.message().contains(says),
                "{:?} lacks {says:?}",
                err.message()
            );
        }
        let info = client
            .info(wire::InfoRequest {})
            .await
            .expect("info")
            .into_inner();
        assert_eq!((info.size, info.next_key, info.rejected_batches), (6, 6, 7));

        let mut sampled = client
            .sample(wire::SampleRequest {
                batch_size: 32,
                num_batches: 1,
                timeout_ms: 0,
            })
            .await
            .expect("sample")
            .into_inner();
        let batch = sampled.message().await.expect("ok").expect("a batch");
        let keys = batch.keys.clone();
        let t = Transitions::try_from(batch.batch.expect("rows")).expect("decodes");
        let sent = rows(0, 6);
        assert_eq!(t.action_dim, 2);
        for (r, k) in keys.iter().enumerate() {
            let k = *k as usize;
            assert_eq!(t.action_of(r), sent.action_of(k), "row {r} (key {k}) exact");
            assert_eq!(t.obs[r * D], k as f32);
        }
    })
    .await
    .expect("within the time limit");
}

#[test]
fn a_checkpoint_records_the_action_kind_and_restores_exactly() {
    let dir = std::env::temp_dir().join(format!("buoy-continuous-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("replay.ckpt");
    let mut t = ReplayTable::new(table_cfg(2)).expect("table");
    t.insert(&rows(0, 40)).expect("insert");
    t.write_checkpoint(&path).expect("written");
    let back = ReplayTable::restore(table_cfg(2), &path).expect("restored");
    assert_eq!(back.size(), 40);
    assert_eq!(back.info().actions, ActionSpec::Continuous(2));
    let mut a = t.clone();
    let mut b = back;
    let (sa, sb) = (a.sample(16).expect("a"), b.sample(16).expect("b"));
    assert_eq!(sa.keys, sb.keys);
    assert_eq!(
        sa.transitions.continuous_action,
        sb.transitions.continuous_action
    );
    let err = ReplayTable::restore(table_cfg(0), &path).expect_err("a discrete table refuses it");
    assert!(
        err.to_string().contains("continuous actions of 2 values"),
        "{err}"
    );
    let mut discrete = ReplayTable::new(table_cfg(0)).expect("table");
    let mut d = Transitions::with_obs_dim(D);
    d.push(&[0.0; D], 3, 0.0, &[0.0; D], false, false);
    discrete.insert(&d).expect("insert");
    discrete.write_checkpoint(&path).expect("written");
    let err = ReplayTable::restore(table_cfg(2), &path).expect_err("refused");
    assert!(err.to_string().contains("discrete actions"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
