//! Client channels, set up once per process role: TLS from a CA (and an identity for mutual
//! TLS), the bearer token on every call, a connect timeout, Nagle off. Channels connect
//! lazily, so a client may start before its server; calls to a server that is not up fail
//! with `UNAVAILABLE` and the caller retries with [`crate::backoff`].

use std::path::PathBuf;
use std::time::Duration;

use buoy_proto::auth::AttachBearer;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint, Identity};

use crate::{NetError, read_pem};

/// A channel that attaches the bearer token to every request.
pub type AuthChannel = InterceptedService<Channel, AttachBearer>;

/// How clients reach servers.
#[derive(Clone, Debug)]
pub struct ChannelOptions {
    /// Bearer token sent on every call.
    pub auth_token: Option<String>,
    /// CA certificate (PEM) that signed the servers' certificates; enables TLS.
    pub tls_ca: Option<PathBuf>,
    /// Client certificate and key (PEM) for mutual TLS.
    pub tls_identity: Option<(PathBuf, PathBuf)>,
    /// Server name to verify (defaults to the URL's host).
    pub tls_domain: Option<String>,
    /// How long a connection attempt may take.
    pub connect_timeout: Duration,
}

impl Default for ChannelOptions {
    fn default() -> Self {
        Self {
            auth_token: None,
            tls_ca: None,
            tls_identity: None,
            tls_domain: None,
            connect_timeout: Duration::from_secs(5),
        }
    }
}

/// Makes channels with one set of [`ChannelOptions`]; the PEM files are read once.
#[derive(Clone, Debug)]
pub struct Channels {
    tls: Option<ClientTlsConfig>,
    auth: AttachBearer,
    connect_timeout: Duration,
}

impl Channels {
    /// Reads the TLS files and checks the token.
    pub fn new(opts: &ChannelOptions) -> Result<Self, NetError> {
        let auth =
            AttachBearer::new(opts.auth_token.as_deref()).map_err(|e| NetError::Settings {
                what: "auth token".into(),
                reason: e.to_string(),
            })?;
        let tls = match &opts.tls_ca {
            None => None,
            Some(ca) => {
                let mut t =
                    ClientTlsConfig::new().ca_certificate(Certificate::from_pem(read_pem(ca)?));
                if let Some((cert, key)) = &opts.tls_identity {
                    t = t.identity(Identity::from_pem(read_pem(cert)?, read_pem(key)?));
                }
                if let Some(d) = &opts.tls_domain {
                    t = t.domain_name(d.clone());
                }
                Some(t)
            }
        };
        Ok(Self {
            tls,
            auth,
            connect_timeout: opts.connect_timeout,
        })
    }

    /// A lazily connecting channel to `url` (`http://host:port`, or `https://` with TLS).
    pub fn lazy(&self, url: &str) -> Result<AuthChannel, NetError> {
        Ok(InterceptedService::new(
            self.endpoint(url)?.connect_lazy(),
            self.auth.clone(),
        ))
    }

    /// A channel to `url` that is connected before it is returned (one-shot tools).
    pub async fn connect(&self, url: &str, timeout: Duration) -> Result<AuthChannel, NetError> {
        let ch = self
            .endpoint(url)?
            .timeout(timeout)
            .connect()
            .await
            .map_err(|source| NetError::Connect {
                url: url.to_string(),
                source,
            })?;
        Ok(InterceptedService::new(ch, self.auth.clone()))
    }

    fn endpoint(&self, url: &str) -> Result<Endpoint, NetError> {
        let bad = |e: tonic::transport::Error| NetError::Settings {
            what: format!("endpoint {url}"),
            reason: buoy_base::Chain(&e).to_string(),
        };
        let mut ep = Endpoint::from_shared(url.to_string())
            .map_err(bad)?
            .connect_timeout(self.connect_timeout)
            .tcp_nodelay(true);
        if let Some(t) = &self.tls {
            ep = ep.tls_config(t.clone()).map_err(bad)?;
        }
        Ok(ep)
    }
}
