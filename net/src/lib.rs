//! `buoy-net`: the network layer every buoy process shares as a client, so the replay client,
//! the learner and the actors reach gRPC servers one way: [`channel`] (client channels with
//! TLS, token and limits), [`backoff`] (exponential reconnect delays with jitter seeded per
//! client) and [`stop`] (the one stop signal, and SIGINT/SIGTERM). The servers' scaffolding is
//! `buoy-server`'s, so a process that only connects (an actor) links no server code.
//!
//! Entry points: [`channel::Channels`], [`backoff::Backoff`], [`stop::Stop`].

pub mod backoff;
pub mod channel;
pub mod stop;

use std::path::PathBuf;

/// What setting up the network can fail with.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// A TLS file, token or URL that cannot be used (the user's settings).
    #[error("{what}: {reason}")]
    Settings {
        /// Which setting.
        what: String,
        /// Why it is unusable.
        reason: String,
    },
    /// A PEM file that cannot be read.
    #[error("cannot read {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A server that cannot be reached.
    #[error("cannot reach {url}")]
    Connect {
        /// Where.
        url: String,
        /// What tonic said.
        #[source]
        source: tonic::transport::Error,
    },
    /// The server stopped with an error.
    #[error("{server} server failed")]
    Serve {
        /// Which server.
        server: &'static str,
        /// What tonic said.
        #[source]
        source: tonic::transport::Error,
    },
}

impl NetError {
    /// Whether the user's settings caused it (a usage error, not a runtime failure).
    pub fn is_settings(&self) -> bool {
        matches!(self, Self::Settings { .. } | Self::Read { .. })
    }
}

/// The bytes of a PEM file, or [`NetError::Read`] naming it.
pub fn read_pem(path: &PathBuf) -> Result<Vec<u8>, NetError> {
    std::fs::read(path).map_err(|source| NetError::Read {
        path: path.clone(),
        source,
    })
}
