//! Shared-token authentication: `authorization: Bearer <token>` on every RPC.

use std::sync::Arc;

use subtle::ConstantTimeEq;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::{Request, Status};

/// Server side: with a token configured, refuses every request without the matching bearer
/// header (`UNAUTHENTICATED`); without one, lets everything through. The comparison runs in
/// constant time over the header bytes.
#[derive(Clone, Debug, Default)]
pub struct RequireBearer {
    expected: Option<Arc<[u8]>>,
}

impl RequireBearer {
    /// Requires `token` when it is `Some`.
    pub fn new(token: Option<&str>) -> Self {
        Self {
            expected: token.map(|t| Arc::from(format!("Bearer {t}").into_bytes())),
        }
    }

    /// Checks one request's metadata.
    pub fn check(&self, metadata: &tonic::metadata::MetadataMap) -> Result<(), Status> {
        let Some(expected) = &self.expected else {
            return Ok(());
        };
        let got = metadata
            .get("authorization")
            .map(|v| v.as_bytes())
            .unwrap_or_default();
        if bool::from(got.ct_eq(expected)) {
            Ok(())
        } else {
            Err(Status::unauthenticated("missing or wrong bearer token"))
        }
    }
}

impl Interceptor for RequireBearer {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        self.check(req.metadata())?;
        Ok(req)
    }
}

/// Client side: adds `authorization: Bearer <token>` to every request when a token is set.
#[derive(Clone, Debug, Default)]
pub struct AttachBearer {
    header: Option<MetadataValue<Ascii>>,
}

/// A token that cannot travel in an HTTP header.
#[derive(Debug, thiserror::Error)]
#[error("the auth token must be visible ASCII without spaces")]
pub struct BadToken;

impl AttachBearer {
    /// Attaches `token` when it is `Some`.
    pub fn new(token: Option<&str>) -> Result<Self, BadToken> {
        let header = match token {
            None => None,
            Some(t) if t.is_empty() || !t.bytes().all(|b| b.is_ascii_graphic()) => {
                return Err(BadToken);
            }
            Some(t) => Some(format!("Bearer {t}").parse().map_err(|_| BadToken)?),
        };
        Ok(Self { header })
    }
}

impl Interceptor for AttachBearer {
    fn call(&mut self, mut req: Request<()>) -> Result<Request<()>, Status> {
        if let Some(h) = &self.header {
            req.metadata_mut().insert("authorization", h.clone());
        }
        Ok(req)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request_with(header: Option<&str>) -> Request<()> {
        let mut r = Request::new(());
        if let Some(h) = header {
            r.metadata_mut()
                .insert("authorization", h.parse().expect("ascii"));
        }
        r
    }

    #[test]
    fn a_configured_token_is_required_exactly() {
        let mut auth = RequireBearer::new(Some("s3cret"));
        assert!(auth.call(request_with(Some("Bearer s3cret"))).is_ok());
        for bad in [
            None,
            Some("Bearer s3cre"),
            Some("Bearer s3cret2"),
            Some("s3cret"),
            Some("Basic s3cret"),
        ] {
            let err = auth.call(request_with(bad)).expect_err("refused");
            assert_eq!(err.code(), tonic::Code::Unauthenticated, "{bad:?}");
        }
    }

    #[test]
    fn without_a_token_everything_passes() {
        let mut auth = RequireBearer::new(None);
        assert!(auth.call(request_with(None)).is_ok());
        assert!(auth.call(request_with(Some("Bearer x"))).is_ok());
    }

    #[test]
    fn the_client_interceptor_attaches_what_the_server_expects() {
        let mut client = AttachBearer::new(Some("tok-1")).expect("valid token");
        let req = client.call(Request::new(())).expect("attached");
        assert!(
            RequireBearer::new(Some("tok-1"))
                .check(req.metadata())
                .is_ok()
        );
        assert!(AttachBearer::new(Some("has space")).is_err());
        assert!(AttachBearer::new(Some("")).is_err());
    }
}
