//! Hostile input against a running replay server and learner, both with an auth token: random
//! bytes on their ports, calls without the token, NaN transitions, oversized messages and
//! malformed episode reports are all refused; the servers keep serving and store nothing.

mod common;

use std::io::{Read, Write};
use std::time::Duration;

use buoy_proto::{Transitions, wire};
use buoy_replay_client::{ClientOptions, ReplayClient, ReplayClientError};
use common::{p, start, temp_dir};
use tonic::Code;

const TOKEN: &str = "s3cret-token-for-the-test";

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

fn garbage(addr: &str) {
    let mut s = std::net::TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    let mut x = 0x2545_F491_4F6C_DD1Du64;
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

fn authed<T>(msg: T, token: Option<&str>) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    if let Some(t) = token {
        r.metadata_mut().insert(
            "authorization",
            format!("Bearer {t}").parse().expect("header"),
        );
    }
    r
}

/// Rows of the size a `buoy replay` started from the default preset stores.
fn rows(n: usize, value: f32) -> Transitions {
    let dim = buoy_config::Preset::Default.config().env.policy_obs_dim();
    let mut t = Transitions::with_obs_dim(dim);
    for i in 0..n {
        t.push(
            &vec![value; dim],
            (i % 5) as u32,
            0.0,
            &vec![0.5; dim],
            false,
            false,
        );
    }
    t
}

#[test]
fn hostile_input_is_refused_and_both_servers_keep_serving() {
    let dir = temp_dir("hostile");
    let token = dir.join("token");
    std::fs::write(&token, TOKEN).expect("token");
    let replay = start(&[
        "replay",
        "--listen",
        "127.0.0.1:0",
        "--min-size",
        "1",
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
        "--auth-token-file",
        p(&token),
    ]);
    let (rurl, lurl) = (replay.url(), learner.url());
    for url in [&rurl, &lurl] {
        garbage(url.trim_start_matches("http://"));
    }
    rt().block_on(async {
        // Without the token, or with a wrong one: refused everywhere.
        let mut rc = wire::replay_client::ReplayClient::connect(rurl.clone())
            .await
            .expect("connect replay");
        let mut lc = wire::policy_client::PolicyClient::connect(lurl.clone())
            .await
            .expect("connect learner");
        for bad in [None, Some("wrong")] {
            let e = rc
                .info(authed(wire::InfoRequest {}, bad))
                .await
                .expect_err("replay");
            assert_eq!(e.code(), Code::Unauthenticated);
            let e = lc
                .status(authed(wire::LearnerStatusRequest {}, bad))
                .await
                .expect_err("learner");
            assert_eq!(e.code(), Code::Unauthenticated);
            let e = lc
                .get(authed(wire::GetPolicyRequest::default(), bad))
                .await
                .expect_err("weights");
            assert_eq!(e.code(), Code::Unauthenticated);
        }
        // With it: served, after the garbage.
        let info = rc
            .info(authed(wire::InfoRequest {}, Some(TOKEN)))
            .await
            .expect("replay serves")
            .into_inner();
        assert_eq!(info.size, 0);

        // NaN observations and an oversized batch are refused; nothing is stored.
        let client = ReplayClient::new(&ClientOptions {
            endpoints: vec![rurl.clone()],
            auth_token: Some(TOKEN.into()),
            ..Default::default()
        })
        .expect("client");
        let mut w = client.writer(1, 1);
        let nan = w.send(&rows(8, f32::NAN)).await;
        let nan = match nan {
            Err(e) => e,
            Ok(_) => w.flush().await.expect_err("NaN batch refused"),
        };
        assert_eq!(nan.code(), Some(Code::InvalidArgument), "{nan}");
        // A batch over the message limit: our client refuses it before sending, at once and
        // saying why (sent, the transport would reset the stream, which reads as a lost
        // connection and is retried).
        let big = rows(200_000, 1.0);
        let mut w = client.writer(2, 1);
        let e = w.send(&big).await.expect_err("over the message limit");
        assert!(
            matches!(e, ReplayClientError::TooLarge { rows: 200_000, bytes, limit, .. } if bytes > limit),
            "{e}"
        );
        // A client that does not check meets the server's own limit (OUT_OF_RANGE, before the
        // message is decoded); nothing of it is stored (checked below).
        let mut raw = wire::replay_client::ReplayClient::connect(rurl.clone())
            .await
            .expect("connect replay")
            .max_encoding_message_size(usize::MAX);
        let one = tokio_stream::iter([wire::TransitionBatch::from(&big)]);
        let refused = match raw.insert(authed(one, Some(TOKEN))).await {
            Err(s) => s,
            Ok(r) => r.into_inner().message().await.expect_err("refused"),
        };
        assert_eq!(refused.code(), Code::OutOfRange, "{refused}");
        assert!(refused.message().contains("too large"), "{refused}");
        let info = client.info(0).await.expect("info");
        assert_eq!(info.size, 0, "nothing stored from refused batches");

        // Malformed episode reports: NaN statistics, too many episodes, an oversized message.
        let nan_stats = wire::EpisodeReport {
            actor_id: 9,
            episodes: vec![wire::EpisodeStats {
                tracking_error: f64::NAN,
                steps: 100,
                ..Default::default()
            }],
            env_steps: 1_000_000,
            ..Default::default()
        };
        let e = lc
            .report_episodes(authed(nan_stats, Some(TOKEN)))
            .await
            .expect_err("NaN stats");
        assert_eq!(e.code(), Code::InvalidArgument);
        let flood = wire::EpisodeReport {
            actor_id: 9,
            episodes: vec![wire::EpisodeStats::default(); 200_000],
            ..Default::default()
        };
        let e = lc
            .report_episodes(authed(flood, Some(TOKEN)))
            .await
            .expect_err("oversized report");
        assert_ne!(e.code(), Code::Ok, "{e}");
        let s = lc
            .status(authed(wire::LearnerStatusRequest {}, Some(TOKEN)))
            .await
            .expect("learner serves")
            .into_inner();
        assert_eq!(s.env_steps, 0, "nothing counted from refused reports");
        assert!(s.actors.is_empty(), "{s:?}");
    });
    // Still serving afterwards: a good batch goes in.
    rt().block_on(async {
        let client = ReplayClient::new(&ClientOptions {
            endpoints: vec![rurl.clone()],
            auth_token: Some(TOKEN.into()),
            ..Default::default()
        })
        .expect("client");
        let mut w = client.writer(3, 1);
        w.send(&rows(16, 0.25)).await.expect("sent");
        w.flush().await.expect("acked");
        let i = client.info(0).await.expect("info");
        assert_eq!(i.size, 16, "only the good batch is stored");
    });
    let _ = std::fs::remove_dir_all(&dir);
}

/// A CA and a certificate for `localhost` signed by it: (ca.pem, cert.pem, key.pem).
fn certificates(dir: &std::path::Path) -> (String, String, String) {
    let ca_key = rcgen::KeyPair::generate().expect("key");
    let mut ca_params = rcgen::CertificateParams::new(Vec::<String>::new()).expect("params");
    ca_params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    let ca = ca_params.self_signed(&ca_key).expect("ca");
    let issuer = rcgen::Issuer::from_params(&ca_params, &ca_key);
    let key = rcgen::KeyPair::generate().expect("key");
    let cert = rcgen::CertificateParams::new(vec!["localhost".to_string()])
        .expect("params")
        .signed_by(&key, &issuer)
        .expect("signed");
    let files = (
        dir.join("ca.pem"),
        dir.join("cert.pem"),
        dir.join("key.pem"),
    );
    std::fs::write(&files.0, ca.pem()).expect("write");
    std::fs::write(&files.1, cert.pem()).expect("write");
    std::fs::write(&files.2, key.serialize_pem()).expect("write");
    (
        p(&files.0).to_string(),
        p(&files.1).to_string(),
        p(&files.2).to_string(),
    )
}

#[test]
fn training_runs_over_tls_end_to_end_and_plaintext_is_refused() {
    let dir = temp_dir("tls");
    let (ca, cert, key) = certificates(&dir);
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, common::TINY).expect("config");
    let replay = start(&[
        "replay",
        "--listen",
        "127.0.0.1:0",
        "--min-size",
        "64",
        "--tls-cert",
        &cert,
        "--tls-key",
        &key,
    ]);
    let port = |proc: &common::Proc| {
        proc.ready
            .listening
            .as_deref()
            .and_then(|a| a.rsplit(':').next())
            .expect("port")
            .to_string()
    };
    let rurl = format!("https://localhost:{}", port(&replay));
    let learner = start(&[
        "learner",
        "--listen",
        "127.0.0.1:0",
        "--replay",
        &rurl,
        "--tls-ca",
        &ca,
        "--tls-cert",
        &cert,
        "--tls-key",
        &key,
        "--run-dir",
        p(&dir.join("run")),
        "--config",
        p(&cfg),
    ]);
    let lurl = format!("https://localhost:{}", port(&learner));
    let _actor = start(&[
        "actor",
        "--replay",
        &rurl,
        "--learner",
        &lurl,
        "--tls-ca",
        &ca,
        "--config",
        p(&cfg),
    ]);
    let pem = std::fs::read(&ca).expect("ca");
    rt().block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(lurl.clone())
            .expect("url")
            .tls_config(
                tonic::transport::ClientTlsConfig::new()
                    .ca_certificate(tonic::transport::Certificate::from_pem(pem)),
            )
            .expect("tls")
            .connect()
            .await
            .expect("TLS connection to the learner");
        let mut c = wire::policy_client::PolicyClient::new(channel);
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        loop {
            let s = c
                .status(wire::LearnerStatusRequest {})
                .await
                .expect("status over TLS")
                .into_inner();
            // Actor → replay → learner → actor, every hop over TLS.
            if s.updates >= 50 && s.env_steps > 0 && s.actors.iter().any(|a| a.policy_version > 1) {
                break;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "no training over TLS: {s:?}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        // Plaintext to either TLS port is refused.
        for url in [&rurl, &lurl] {
            let plain = url.replace("https://", "http://");
            let refused = match wire::policy_client::PolicyClient::connect(plain.clone()).await {
                Err(_) => true,
                Ok(mut c) => c.status(wire::LearnerStatusRequest {}).await.is_err(),
            };
            assert!(refused, "{plain} answered in plaintext");
        }
    });
    let _ = std::fs::remove_dir_all(&dir);
}
