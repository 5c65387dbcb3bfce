//! The one JSON line a role prints on stdout once it serves: defined, written and read here only.
//!
//! A server (replay, learner) says where it listens and where its metrics are; an actor says
//! who it is and which servers it streams to. Launchers (`buoy cluster local`, `buoy bench
//! replay`, the tests) read the first stdout line of a child with [`ReadyLine::parse`].

use serde::{Deserialize, Serialize};

/// The ready line. Fields a role does not have are left out of the line.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReadyLine {
    /// A server's gRPC address (`host:port`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub listening: Option<String>,
    /// A server's metrics endpoint (`host:port`), when it serves one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics: Option<String>,
    /// An actor's id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actor_id: Option<u64>,
    /// The replay shards an actor inserts into.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub replay: Vec<String>,
    /// The learner an actor follows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learner: Option<String>,
}

impl ReadyLine {
    /// A server's line: where `listener` (and `metrics`) are bound. O(1).
    pub fn server(
        listener: &tokio::net::TcpListener,
        metrics: Option<&tokio::net::TcpListener>,
    ) -> Self {
        let addr = |l: &tokio::net::TcpListener| l.local_addr().ok().map(|a| a.to_string());
        ReadyLine {
            listening: addr(listener),
            metrics: metrics.and_then(addr),
            ..ReadyLine::default()
        }
    }

    /// An actor's line. O(shards).
    pub fn actor(actor_id: u64, replay: &[String], learner: &str) -> Self {
        ReadyLine {
            actor_id: Some(actor_id),
            replay: replay.to_vec(),
            learner: Some(learner.to_string()),
            ..ReadyLine::default()
        }
    }

    /// Reads a line as a role printed it; `None` for anything else. O(line).
    pub fn parse(line: &str) -> Option<Self> {
        serde_json::from_str(line.trim()).ok()
    }
}

impl std::fmt::Display for ReadyLine {
    /// The line as printed: one JSON object.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let json = serde_json::to_string(self).map_err(|_| std::fmt::Error)?;
        f.write_str(&json)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_server_line_round_trips_and_leaves_out_what_it_lacks() {
        let line = ReadyLine {
            listening: Some("127.0.0.1:4000".into()),
            ..ReadyLine::default()
        };
        assert_eq!(line.to_string(), r#"{"listening":"127.0.0.1:4000"}"#);
        assert_eq!(ReadyLine::parse(&line.to_string()), Some(line));
    }

    #[test]
    fn an_actor_line_round_trips() {
        let line = ReadyLine::actor(3, &["http://a:1".into(), "http://b:2".into()], "http://l:3");
        assert_eq!(
            line.to_string(),
            r#"{"actor_id":3,"replay":["http://a:1","http://b:2"],"learner":"http://l:3"}"#
        );
        assert_eq!(ReadyLine::parse(&line.to_string()), Some(line));
    }

    #[test]
    fn anything_else_is_not_a_ready_line() {
        assert_eq!(ReadyLine::parse("listening on 127.0.0.1:4000"), None);
        assert_eq!(ReadyLine::parse(r#"{"listen":"127.0.0.1:4000"}"#), None);
        assert_eq!(ReadyLine::parse(r#"{"listening":4000}"#), None);
    }
}
