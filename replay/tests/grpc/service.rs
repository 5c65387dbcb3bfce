//! The replay service over real gRPC on 127.0.0.1:0: exact round trip, rate-limiter timeout,
//! refused batches that store nothing while the server keeps serving.

use std::time::Duration;

use buoy_proto::{Transitions, wire};
use buoy_replay::service::{ReplayService, ServiceConfig};
use buoy_replay::{RateLimiterConfig, ReplayTable, SamplerConfig, TableConfig};
use tokio_stream::wrappers::TcpListenerStream;
use wire::replay_client::ReplayClient;

const D: usize = 3;

fn rows(from: usize, n: usize) -> Transitions {
    let mut t = Transitions::with_obs_dim(D);
    for i in from..from + n {
        let f = i as f32;
        t.push(
            &[f, 2.0 * f, -f],
            (i % 5) as u32,
            f * 0.1,
            &[f + 1.0, 0.0, 0.0],
            false,
            i % 10 == 9,
        );
    }
    t
}

async fn serve(min_size: u64) -> (ReplayClient<tonic::transport::Channel>, ReplayService) {
    let table = ReplayTable::new(TableConfig {
        capacity: 1000,
        obs_dim: D,
        num_actions: 5,
        action_dim: 0,
        max_batch_rows: 100,
        sampler: SamplerConfig::Uniform,
        rate_limiter: RateLimiterConfig {
            min_size,
            samples_per_insert: None,
            error_buffer: 1.0,
        },
        seed: 3,
    })
    .expect("valid");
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
    let server = wire::replay_server::ReplayServer::new(svc.clone());
    tokio::spawn(
        tonic::transport::Server::builder()
            .add_service(server)
            .serve_with_incoming(TcpListenerStream::new(listener)),
    );
    let client = ReplayClient::connect(format!("http://{addr}"))
        .await
        .expect("connect");
    (client, svc)
}

async fn insert_all(
    client: &mut ReplayClient<tonic::transport::Channel>,
    batches: Vec<Transitions>,
) -> Result<Vec<wire::InsertAck>, tonic::Status> {
    let msgs: Vec<wire::TransitionBatch> =
        batches.iter().map(wire::TransitionBatch::from).collect();
    let mut acks = client.insert(tokio_stream::iter(msgs)).await?.into_inner();
    let mut out = Vec::new();
    while let Some(a) = acks.message().await? {
        out.push(a);
    }
    Ok(out)
}

#[tokio::test]
async fn inserted_rows_come_back_exactly() {
    tokio::time::timeout(Duration::from_secs(20), async {
        let (mut client, _svc) = serve(1).await;
        let acks = insert_all(&mut client, vec![rows(0, 10), rows(10, 20), rows(30, 5)])
            .await
            .expect("inserted");
        let firsts: Vec<(u64, u32)> = acks.iter().map(|a| (a.first_key, a.items)).collect();
        assert_eq!(firsts, vec![(0, 10), (10, 20), (30, 5)]);
        assert_eq!(acks[2].table_size, 35);
        let mut stream = client
            .sample(wire::SampleRequest {
                batch_size: 16,
                num_batches: 3,
                timeout_ms: 1000,
            })
            .await
            .expect("sample")
            .into_inner();
        let mut batches = 0;
        while let Some(b) = stream.message().await.expect("batch") {
            batches += 1;
            let t = Transitions::try_from(b.batch.expect("batch present")).expect("decodes");
            assert_eq!(t.rows(), 16);
            for (r, &k) in b.keys.iter().enumerate() {
                let f = k as f32;
                assert_eq!(
                    &t.obs[r * D..(r + 1) * D],
                    &[f, 2.0 * f, -f],
                    "row of key {k}"
                );
                assert_eq!(t.action[r], (k % 5) as u32);
                assert_eq!(t.reward[r], f * 0.1);
                assert_eq!(t.truncated[r], k % 10 == 9);
            }
        }
        assert_eq!(batches, 3);
        let info = client
            .info(wire::InfoRequest {})
            .await
            .expect("info")
            .into_inner();
        assert_eq!(
            (info.size, info.inserted_total, info.sampled_total),
            (35, 35, 48)
        );
    })
    .await
    .expect("within the time limit");
}

#[tokio::test]
async fn sampling_below_min_size_times_out_with_deadline_exceeded() {
    tokio::time::timeout(Duration::from_secs(20), async {
        let (mut client, _svc) = serve(50).await;
        insert_all(&mut client, vec![rows(0, 10)])
            .await
            .expect("inserted");
        let mut stream = client
            .sample(wire::SampleRequest {
                batch_size: 4,
                num_batches: 1,
                timeout_ms: 100,
            })
            .await
            .expect("accepted")
            .into_inner();
        let err = stream.message().await.expect_err("times out");
        assert_eq!(err.code(), tonic::Code::DeadlineExceeded);
        let info = client
            .info(wire::InfoRequest {})
            .await
            .expect("info")
            .into_inner();
        let rl = info.rate_limiter.expect("limiter info");
        assert!(
            !rl.can_sample && rl.sample_waits == 1 && rl.timeouts == 1,
            "{rl:?}"
        );
        // A sampler that is waiting is released by the insert that reaches min_size.
        let mut waiting = client.clone();
        let pending = tokio::spawn(async move {
            let mut s = waiting
                .sample(wire::SampleRequest {
                    batch_size: 4,
                    num_batches: 1,
                    timeout_ms: 5000,
                })
                .await?
                .into_inner();
            s.message().await
        });
        tokio::time::sleep(Duration::from_millis(50)).await;
        insert_all(&mut client, vec![rows(10, 40)])
            .await
            .expect("inserted");
        let got = pending
            .await
            .expect("joined")
            .expect("released")
            .expect("a batch");
        assert_eq!(got.keys.len(), 4);
    })
    .await
    .expect("within the time limit");
}

#[tokio::test]
async fn malformed_batches_are_refused_and_the_server_keeps_serving() {
    tokio::time::timeout(Duration::from_secs(20), async {
        let (mut client, _svc) = serve(1).await;
        insert_all(&mut client, vec![rows(0, 5)])
            .await
            .expect("inserted");
        let mut nan = rows(5, 3);
        nan.reward[2] = f32::NAN;
        let mut dim = rows(5, 3);
        dim.obs_dim = 4;
        let mut action = rows(5, 3);
        action.action[0] = 77;
        let mut ragged = wire::TransitionBatch::from(&rows(5, 3));
        ragged.obs.truncate(7);
        for bad in [
            wire::TransitionBatch::from(&nan),
            wire::TransitionBatch::from(&dim),
            wire::TransitionBatch::from(&action),
            wire::TransitionBatch::from(&rows(5, 101)),
            ragged,
        ] {
            let mut acks = client
                .insert(tokio_stream::iter(vec![bad]))
                .await
                .expect("stream opens")
                .into_inner();
            let err = acks.message().await.expect_err("refused");
            assert_eq!(
                err.code(),
                tonic::Code::InvalidArgument,
                "{}",
                err.message()
            );
        }
        let info = client
            .info(wire::InfoRequest {})
            .await
            .expect("info")
            .into_inner();
        assert_eq!(
            (info.size, info.next_key, info.rejected_batches),
            (5, 5, 5),
            "nothing stored from them"
        );
        let acks = insert_all(&mut client, vec![rows(5, 2)])
            .await
            .expect("still serving");
        assert_eq!(acks[0].first_key, 5);
        let bad = client
            .sample(wire::SampleRequest {
                batch_size: 0,
                num_batches: 1,
                timeout_ms: 0,
            })
            .await;
        assert_eq!(
            bad.expect_err("refused").code(),
            tonic::Code::InvalidArgument
        );
    })
    .await
    .expect("within the time limit");
}
