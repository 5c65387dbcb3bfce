//! A hostile client holding the token against a running learner's `Policy` service: thousands
//! of reports with impossible step counts, versions, latencies and figures, a flood of actor
//! ids, held `Get` calls, more `Watch` streams than allowed and dropped ones, garbage bytes and
//! calls without the token. Afterwards the learner is alive, its counters are exactly what the
//! honest reports said, its actor table and memory are bounded, and a real `buoy actor` trains it.

mod common;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use buoy_proto::wire;
use common::{p, start, temp_dir};
use tonic::Code;

const TOKEN: &str = "another-s3cret-token";
const MAX_ACTORS: usize = 16;
const MAX_WATCHERS: usize = 32;

type Client = wire::policy_client::PolicyClient<tonic::transport::Channel>;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}

fn authed<T>(msg: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.metadata_mut().insert(
        "authorization",
        format!("Bearer {TOKEN}").parse().expect("header"),
    );
    r
}

fn episode(steps: u32) -> wire::EpisodeStats {
    wire::EpisodeStats {
        episode_return: -3.0,
        tracking_error: 0.2,
        settled_error: 0.1,
        hit_rate: 0.5,
        steps,
        ..Default::default()
    }
}

fn report(actor_id: u64, env_steps: u64) -> wire::EpisodeReport {
    wire::EpisodeReport {
        actor_id,
        env_steps,
        ..Default::default()
    }
}

/// Sends `r` and returns the refusal's code and message (`Ok` for an accepted report).
async fn send(c: &mut Client, r: wire::EpisodeReport) -> (Code, String) {
    match c.report_episodes(authed(r)).await {
        Ok(_) => (Code::Ok, String::new()),
        Err(s) => (s.code(), s.message().to_string()),
    }
}

async fn status(c: &mut Client) -> wire::LearnerStatus {
    c.status(authed(wire::LearnerStatusRequest {}))
        .await
        .expect("the learner answers")
        .into_inner()
}

/// Resident memory of process `pid`, bytes.
fn rss(pid: u32) -> u64 {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    text.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|kb| kb.parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

fn garbage(addr: &str) {
    let Ok(mut s) = std::net::TcpStream::connect(addr) else {
        return;
    };
    let _ = s.set_read_timeout(Some(Duration::from_secs(5)));
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    let bytes: Vec<u8> = (0..65_536)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    let _ = s.write_all(&bytes);
    let mut sink = Vec::new();
    let _ = s.read_to_end(&mut sink);
}

/// Every kind of impossible report, each refused with INVALID_ARGUMENT naming its field.
async fn impossible_reports(c: &mut Client) {
    let cases: Vec<(wire::EpisodeReport, &str)> = vec![
        (report(7, 1 << 63), "env_steps"),
        (report(7, u64::MAX), "env_steps"),
        (
            wire::EpisodeReport {
                policy_version: 1_000_000,
                ..report(7, 10)
            },
            "policy_version",
        ),
        (
            wire::EpisodeReport {
                adoption_latency_us: vec![u64::MAX],
                ..report(7, 10)
            },
            "adoption_latency_us",
        ),
        (
            wire::EpisodeReport {
                adoption_latency_us: vec![5; 20_000],
                ..report(7, 10)
            },
            "adoption_latency_us",
        ),
        (
            wire::EpisodeReport {
                episodes: vec![episode(u32::MAX)],
                ..report(7, 10)
            },
            "steps",
        ),
        (
            wire::EpisodeReport {
                episodes: vec![wire::EpisodeStats {
                    episode_return: f64::INFINITY,
                    ..episode(100)
                }],
                ..report(7, 10)
            },
            "finite",
        ),
        (
            wire::EpisodeReport {
                episodes: vec![wire::EpisodeStats {
                    policy_version: 99,
                    ..episode(100)
                }],
                ..report(7, 10)
            },
            "policy_version",
        ),
        (
            wire::EpisodeReport {
                episodes: vec![episode(100); 20_000],
                ..report(7, 10)
            },
            "episodes",
        ),
    ];
    // Thousands of them, every kind over and over (the megabyte-sized ones fewer times).
    for round in 0..400 {
        for (r, field) in &cases {
            let big = r.episodes.len() > 1000 || r.adoption_latency_us.len() > 1000;
            if big && round % 40 != 0 {
                continue;
            }
            let (code, msg) = send(c, r.clone()).await;
            assert_eq!(code, Code::InvalidArgument, "round {round}: {msg}");
            assert!(msg.contains(field), "{msg:?} does not name {field}");
        }
    }
}

#[test]
fn a_hostile_client_records_nothing_and_a_real_actor_trains_the_learner_afterwards() {
    let dir = temp_dir("hostile-policy");
    let token = dir.join("token");
    std::fs::write(&token, TOKEN).expect("token");
    let cfg = dir.join("tiny.toml");
    let limits = format!(
        "[learner]\nmax_actors = {MAX_ACTORS}\nmax_watchers = {MAX_WATCHERS}\nmax_get_wait_ms = 2000\n"
    );
    std::fs::write(&cfg, common::TINY.replace("[learner]\n", &limits)).expect("config");
    let replay = start(&[
        "replay",
        "--listen",
        "127.0.0.1:0",
        "--min-size",
        "64",
        "--auth-token-file",
        p(&token),
    ]);
    let learner = start(&[
        "learner",
        "--listen",
        "127.0.0.1:0",
        "--replay",
        &replay.url(),
        "--run-dir",
        p(&dir.join("run")),
        "--config",
        p(&cfg),
        "--auth-token-file",
        p(&token),
    ]);
    let lurl = learner.url();
    garbage(lurl.trim_start_matches("http://"));
    let before = rss(learner.child.id());
    rt().block_on(async {
        tokio::time::timeout(Duration::from_secs(240), async {
            let mut c = Client::connect(lurl.clone()).await.expect("connect");
            // Without the token: refused.
            let e = c
                .report_episodes(tonic::Request::new(report(1, 5)))
                .await
                .expect_err("no token");
            assert_eq!(e.code(), Code::Unauthenticated);

            // The honest actor: three reports of 1000 steps and two episodes each.
            for _ in 0..3 {
                let r = wire::EpisodeReport {
                    episodes: vec![episode(100), episode(100)],
                    ..report(1, 1000)
                };
                assert_eq!(send(&mut c, r).await.0, Code::Ok);
            }
            impossible_reports(&mut c).await;

            // An id flood: the table holds max_actors, the rest are refused.
            let mut refused = 0;
            for id in 0..5000u64 {
                let (code, msg) = send(&mut c, report(1_000_000 + id * 7919, 0)).await;
                match code {
                    Code::Ok => {}
                    Code::ResourceExhausted => {
                        assert!(msg.contains("max_actors"), "{msg}");
                        refused += 1;
                    }
                    other => panic!("{other:?}: {msg}"),
                }
            }
            assert_eq!(refused, 5000 - (MAX_ACTORS - 1));

            // Held Get calls asking to wait forever are capped server-side.
            let started = Instant::now();
            let e = c
                .get(authed(wire::GetPolicyRequest {
                    min_version: u64::MAX,
                    timeout_ms: u32::MAX,
                }))
                .await
                .expect_err("no such version");
            assert_eq!(e.code(), Code::DeadlineExceeded);
            assert!(started.elapsed() < Duration::from_secs(10), "capped at 2 s");
            let mut held = Vec::new();
            for _ in 0..200 {
                let mut c2 = c.clone();
                held.push(tokio::spawn(async move {
                    let _ = c2
                        .get(authed(wire::GetPolicyRequest {
                            min_version: u64::MAX,
                            timeout_ms: 0,
                        }))
                        .await;
                }));
            }
            for h in held.drain(..100) {
                h.abort();
            }
            // A hundred calls cancelled at once are a hundred stream resets, which the server's
            // HTTP/2 guard against rapid resets may answer by closing that connection (a real
            // client reconnects): the rest runs on a new one.
            let mut c = Client::connect(lurl.clone()).await.expect("connect");

            // Watch streams: max_watchers at once, RESOURCE_EXHAUSTED beyond; dropped ones
            // give their slots back.
            let mut streams = Vec::new();
            for _ in 0..MAX_WATCHERS {
                streams.push(
                    c.watch(authed(wire::WatchPolicyRequest { after_version: 0 }))
                        .await
                        .expect("within the limit"),
                );
            }
            let e = c
                .watch(authed(wire::WatchPolicyRequest { after_version: 0 }))
                .await
                .expect_err("one too many");
            assert_eq!(e.code(), Code::ResourceExhausted);
            assert!(e.message().contains(&MAX_WATCHERS.to_string()), "{e}");
            drop(streams);
            let deadline = Instant::now() + Duration::from_secs(20);
            let again = loop {
                match c
                    .watch(authed(wire::WatchPolicyRequest { after_version: 0 }))
                    .await
                {
                    Ok(s) => break s,
                    Err(e) if e.code() == Code::ResourceExhausted => {
                        assert!(Instant::now() < deadline, "slots never came back");
                        tokio::time::sleep(Duration::from_millis(50)).await;
                    }
                    // The dropped streams' resets may close this connection too (as above).
                    Err(e) if e.code() == Code::Unknown && e.message().contains("transport") => {
                        assert!(Instant::now() < deadline, "{e}");
                        c = Client::connect(lurl.clone()).await.expect("connect");
                    }
                    Err(e) => panic!("{e}"),
                }
            };
            drop(again);
            for h in held {
                h.abort();
            }

            let s = status(&mut c).await;
            assert_eq!(s.env_steps, 3000, "exactly the honest reports");
            assert_eq!(s.episodes, 6);
            assert!(s.actors.len() <= MAX_ACTORS, "{} actors", s.actors.len());
            let honest = s.actors.iter().find(|a| a.actor_id == 1).expect("actor 1");
            assert_eq!((honest.env_steps, honest.episodes), (3000, 6));
            assert!(s.adoption_latency_p99_ms.is_nan(), "no latency was kept");
        })
        .await
        .expect("within the time limit");
    });
    garbage(lurl.trim_start_matches("http://"));
    let after = rss(learner.child.id());
    assert!(
        after < before + (64 << 20),
        "resident memory grew from {before} to {after} bytes"
    );

    // A real actor trains the learner afterwards (with an id the table holds: the flood took
    // every other slot, which stay taken until they fall silent for `actor_timeout_s`).
    let _actor = start(&[
        "actor",
        "--actor-id",
        "1",
        "--replay",
        &replay.url(),
        "--learner",
        &lurl,
        "--config",
        p(&cfg),
        "--auth-token-file",
        p(&token),
    ]);
    rt().block_on(async {
        tokio::time::timeout(Duration::from_secs(120), async {
            let mut c = Client::connect(lurl.clone()).await.expect("connect");
            loop {
                let s = status(&mut c).await;
                if s.updates >= 50 && s.env_steps > 3000 && s.policy_version > 1 {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
        .await
        .expect("the actor trains the learner");
    });
    let _ = std::fs::remove_dir_all(&dir);
}
