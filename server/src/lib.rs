//! `buoy-server`: the server scaffolding for every buoy gRPC service: the service with message limits behind a
//! bearer-token check, the gRPC health service (left open for orchestrators' probes; it
//! reveals nothing but SERVING) and reflection beside it, optional TLS, Nagle off, and a
//! graceful shutdown that lets in-flight calls finish for at most a drain period, so an idle
//! or stalled client cannot hold a checkpoint hostage. [`serve_metrics`] serves Prometheus
//! text on its own address.

use std::convert::Infallible;
use std::path::PathBuf;
use std::time::Duration;

use axum::http::StatusCode;
use buoy_proto::FILE_DESCRIPTOR_SET;
use buoy_proto::auth::RequireBearer;
use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;
use tonic::body::Body;
use tonic::codegen::{Service, http};
use tonic::server::NamedService;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Identity, Server, ServerTlsConfig};

use buoy_net::{NetError, read_pem};

/// PEM files for a server's TLS.
#[derive(Clone, Debug)]
pub struct TlsFiles {
    /// Server certificate chain.
    pub cert: PathBuf,
    /// Server private key.
    pub key: PathBuf,
    /// When set, clients must present a certificate signed by this CA (mutual TLS).
    pub client_ca: Option<PathBuf>,
}

/// Reads the PEM files into a TLS configuration (done before binding: a bad path is the
/// user's mistake).
pub fn server_tls(files: &TlsFiles) -> Result<ServerTlsConfig, NetError> {
    let mut cfg = ServerTlsConfig::new().identity(Identity::from_pem(
        read_pem(&files.cert)?,
        read_pem(&files.key)?,
    ));
    if let Some(ca) = &files.client_ca {
        cfg = cfg.client_ca_root(Certificate::from_pem(read_pem(ca)?));
    }
    Ok(cfg)
}

/// How a gRPC server runs.
#[derive(Clone, Debug)]
pub struct GrpcOptions {
    /// Shared bearer token every service and reflection call must carry.
    pub auth_token: Option<String>,
    /// TLS for the port.
    pub tls: Option<ServerTlsConfig>,
    /// How long in-flight calls may take to finish after the shutdown signal.
    pub drain: Duration,
    /// Which server, for logs and errors.
    pub name: &'static str,
}

impl GrpcOptions {
    /// Plaintext, no token, the default drain of 5 s; `name` labels the logs.
    pub fn new(name: &'static str) -> Self {
        Self {
            auth_token: None,
            tls: None,
            drain: Duration::from_secs(5),
            name,
        }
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

/// Serves `service` (with health and reflection) on `listener` until `shutdown` resolves;
/// then runs `on_shutdown` (so the service can end its long-lived streams), stops accepting,
/// and gives in-flight calls `opts.drain` to finish before it returns.
pub async fn serve_grpc<S>(
    service: S,
    listener: TcpListener,
    opts: GrpcOptions,
    shutdown: impl Future<Output = ()> + Send + 'static,
    on_shutdown: impl FnOnce() + Send + 'static,
) -> Result<(), NetError>
where
    S: Service<http::Request<Body>, Response = http::Response<Body>, Error = Infallible>
        + NamedService
        + Clone
        + Send
        + Sync
        + 'static,
    S::Future: Send + 'static,
{
    let (health, health_svc) = tonic_health::server::health_reporter();
    health.set_serving::<S>().await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| NetError::Settings {
            what: "reflection".into(),
            reason: e.to_string(),
        })?;
    let auth = RequireBearer::new(opts.auth_token.as_deref());
    let mut builder = Server::builder();
    if let Some(tls) = opts.tls {
        builder = builder.tls_config(tls).map_err(|source| NetError::Serve {
            server: opts.name,
            source,
        })?;
    }
    let addr = listener.local_addr().ok();
    tracing::info!(?addr, server = opts.name, "listening");
    let (signalled_tx, signalled_rx) = tokio::sync::oneshot::channel::<()>();
    let server = builder
        .add_service(health_svc)
        .add_service(InterceptedService::new(reflection, auth.clone()))
        .add_service(InterceptedService::new(service, auth))
        .serve_with_incoming_shutdown(incoming(listener), async move {
            shutdown.await;
            on_shutdown();
            let _ = signalled_tx.send(());
        });
    let drain = opts.drain;
    tokio::select! {
        r = server => r.map_err(|source| NetError::Serve { server: opts.name, source }),
        _ = async {
            if signalled_rx.await.is_ok() {
                tokio::time::sleep(drain).await;
            } else {
                std::future::pending::<()>().await;
            }
        } => {
            tracing::warn!(server = opts.name, "connections still open {drain:?} after the shutdown signal; closing");
            Ok(())
        }
    }
}

/// Serves Prometheus text at `GET /metrics` on `listener` until `stop` resolves: `render`'s
/// text with 200, or its error with 500.
pub async fn serve_metrics<F, E>(
    listener: TcpListener,
    render: F,
    stop: impl Future<Output = ()> + Send + 'static,
) where
    F: Fn() -> Result<String, E> + Clone + Send + Sync + 'static,
    E: std::fmt::Display,
{
    let app = axum::Router::new().route(
        "/metrics",
        axum::routing::get(move || {
            let render = render.clone();
            async move {
                match render() {
                    Ok(text) => (StatusCode::OK, text),
                    Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
                }
            }
        }),
    );
    if let Err(e) = axum::serve(listener, app)
        .with_graceful_shutdown(stop)
        .await
    {
        tracing::error!(error = %buoy_base::Chain(&e), "metrics server failed");
    }
}
