//! A complete replay server: the `Replay` service with auth, message limits, optional TLS,
//! gRPC health and reflection beside it, Prometheus metrics on a separate address, periodic
//! checkpoints, and graceful shutdown that finishes in-flight streams and checkpoints last.
//!
//! [`serve`] takes already-bound listeners and a shutdown future, so tests bind port 0 and the
//! binary wires in SIGINT/SIGTERM.

use std::future::Future;
use std::path::PathBuf;
use std::time::Duration;

use buoy_proto::auth::RequireBearer;
use buoy_proto::{FILE_DESCRIPTOR_SET, MAX_MESSAGE_BYTES, wire};
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio_stream::wrappers::TcpListenerStream;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Identity, Server, ServerTlsConfig};

use crate::ReplayError;
use crate::service::ReplayService;

/// PEM files for TLS.
#[derive(Clone, Debug)]
pub struct TlsFiles {
    /// Server certificate chain.
    pub cert: PathBuf,
    /// Server private key.
    pub key: PathBuf,
    /// When set, clients must present a certificate signed by this CA (mutual TLS).
    pub client_ca: Option<PathBuf>,
}

/// How the server runs, beyond the table and service settings.
#[derive(Debug, Default)]
pub struct ServerOptions {
    /// Shared bearer token every `Replay` and reflection RPC must carry. The health service
    /// stays open so that orchestrators' probes work; it reveals nothing but SERVING.
    pub auth_token: Option<String>,
    /// TLS for the gRPC port.
    pub tls: Option<TlsFiles>,
    /// Checkpoint every this often (needs the service's checkpoint path).
    pub checkpoint_every: Option<Duration>,
    /// Serve Prometheus metrics (`GET /metrics`) here.
    pub metrics: Option<TcpListener>,
}

fn read(path: &PathBuf) -> Result<Vec<u8>, ReplayError> {
    std::fs::read(path)
        .map_err(|e| ReplayError::Server(format!("cannot read {}: {e}", path.display())))
}

/// Builds the TLS config from PEM files (read now, so a missing file fails before serving).
pub fn tls_config(files: &TlsFiles) -> Result<ServerTlsConfig, ReplayError> {
    let mut cfg =
        ServerTlsConfig::new().identity(Identity::from_pem(read(&files.cert)?, read(&files.key)?));
    if let Some(ca) = &files.client_ca {
        cfg = cfg.client_ca_root(Certificate::from_pem(read(ca)?));
    }
    Ok(cfg)
}

/// How long open connections may take to finish after a shutdown signal.
const DRAIN: Duration = Duration::from_secs(5);

async fn checkpoint_now(svc: &ReplayService, why: &str) {
    let s = svc.clone();
    match tokio::task::spawn_blocking(move || s.checkpoint()).await {
        Ok(Ok(stats)) => tracing::info!(
            items = stats.items,
            bytes = stats.bytes,
            why,
            "checkpoint written"
        ),
        Ok(Err(status)) => tracing::error!(%status, why, "checkpoint failed"),
        Err(e) => tracing::error!(error = %e, why, "checkpoint task failed"),
    }
}

/// Accepted connections with Nagle's algorithm off: small acks and batches go out at once
/// instead of waiting for the peer's delayed ACK (≈ 40 ms per round trip otherwise).
pub fn incoming(
    listener: TcpListener,
) -> impl tokio_stream::Stream<Item = std::io::Result<tokio::net::TcpStream>> {
    use tokio_stream::StreamExt;
    TcpListenerStream::new(listener).map(|conn| {
        let conn = conn?;
        conn.set_nodelay(true)?;
        Ok(conn)
    })
}

/// Serves `svc` on `listener` until `shutdown` resolves, then stops accepting, lets in-flight
/// RPCs finish, and writes a final checkpoint when the service has a checkpoint path.
pub async fn serve(
    svc: ReplayService,
    listener: TcpListener,
    opts: ServerOptions,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ReplayError> {
    let tls = opts.tls.as_ref().map(tls_config).transpose()?;
    let (stop_tx, stop_rx) = watch::channel(false);

    let (health, health_svc) = tonic_health::server::health_reporter();
    health
        .set_serving::<wire::replay_server::ReplayServer<ReplayService>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| ReplayError::Server(format!("reflection: {e}")))?;
    let auth = RequireBearer::new(opts.auth_token.as_deref());
    let replay = wire::replay_server::ReplayServer::new(svc.clone())
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);

    let mut tasks = Vec::new();
    if let Some(every) = opts.checkpoint_every {
        let (svc, mut stop) = (svc.clone(), stop_rx.clone());
        tasks.push(tokio::spawn(async move {
            let mut tick = tokio::time::interval(every);
            tick.tick().await; // the first tick is immediate
            loop {
                tokio::select! {
                    _ = tick.tick() => checkpoint_now(&svc, "periodic").await,
                    _ = stop.changed() => break,
                }
            }
        }));
    }
    if let Some(listener) = opts.metrics {
        let (svc, mut stop) = (svc.clone(), stop_rx.clone());
        let app = axum::Router::new().route(
            "/metrics",
            axum::routing::get(move || {
                let svc = svc.clone();
                async move {
                    match svc.metrics_text() {
                        Ok(text) => (axum::http::StatusCode::OK, text),
                        Err(s) => (
                            axum::http::StatusCode::INTERNAL_SERVER_ERROR,
                            s.message().to_string(),
                        ),
                    }
                }
            }),
        );
        tasks.push(tokio::spawn(async move {
            let stopped = async move {
                let _ = stop.changed().await;
            };
            if let Err(e) = axum::serve(listener, app)
                .with_graceful_shutdown(stopped)
                .await
            {
                tracing::error!(error = %e, "metrics server failed");
            }
        }));
    }

    let mut builder = Server::builder();
    if let Some(tls) = tls {
        builder = builder
            .tls_config(tls)
            .map_err(|e| ReplayError::Server(format!("tls: {e}")))?;
    }
    let addr = listener.local_addr().ok();
    tracing::info!(?addr, "replay server listening");
    let (signalled_tx, signalled_rx) = tokio::sync::oneshot::channel::<()>();
    let server = builder
        .add_service(health_svc)
        .add_service(InterceptedService::new(reflection, auth.clone()))
        .add_service(InterceptedService::new(replay, auth))
        .serve_with_incoming_shutdown(incoming(listener), {
            let svc = svc.clone();
            async move {
                shutdown.await;
                svc.begin_shutdown();
                let _ = signalled_tx.send(());
            }
        });
    // A client that keeps its connection open (or stops reading) must not hold the shutdown,
    // and with it the checkpoint, hostage: connections get DRAIN to finish.
    let result = tokio::select! {
        r = server => r.map_err(|e| ReplayError::Server(format!("grpc server: {e}"))),
        _ = async {
            if signalled_rx.await.is_ok() {
                tokio::time::sleep(DRAIN).await;
            } else {
                std::future::pending::<()>().await;
            }
        } => {
            tracing::warn!("connections still open {DRAIN:?} after the shutdown signal; closing");
            Ok(())
        }
    };
    let _ = stop_tx.send(true);
    for t in tasks {
        let _ = t.await;
    }
    if svc.has_checkpoint_path() {
        checkpoint_now(&svc, "shutdown").await;
    }
    tracing::info!("replay server stopped");
    result
}
