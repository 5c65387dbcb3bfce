//! A fault proxy for one link: a TCP forwarder on 127.0.0.1 between two roles whose behaviour
//! the soak's nemesis switches at run time. `Pass` forwards bytes as they come; `Slow(d)`
//! holds each chunk `d` before forwarding it (a slow link); `Drop` forwards nothing and reads
//! nothing, so the sender's window fills as if every packet were lost; `Cut` closes every open
//! connection and every new one at once (a reset link). Going back to `Pass` heals it: held
//! bytes flow again, and a cut link accepts new connections.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;

/// What a link does to its traffic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkMode {
    /// Forwards bytes as they come.
    Pass,
    /// Holds each chunk this long before forwarding it.
    Slow(Duration),
    /// Forwards and reads nothing until healed.
    Drop,
    /// Closes every connection, open or new.
    Cut,
}

/// A running proxy: its address and the switch of its mode.
#[derive(Clone, Debug)]
pub struct Link {
    /// Where clients connect (`127.0.0.1:port`).
    pub addr: std::net::SocketAddr,
    /// `a→b` in the report.
    pub name: String,
    mode: Arc<watch::Sender<LinkMode>>,
    counts: Arc<Mutex<LinkCounts>>,
}

/// What a link has carried.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct LinkCounts {
    /// Connections accepted.
    pub connections: u64,
    /// Connections closed by a cut.
    pub cut: u64,
    /// Bytes forwarded, both ways.
    pub bytes: u64,
}

impl Link {
    /// Starts a proxy on 127.0.0.1:0 that forwards to `target` (`host:port`) on the current
    /// tokio runtime. Cost: two tasks per connection.
    pub async fn start(name: &str, target: String) -> std::io::Result<Self> {
        let listener = TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let (tx, _) = watch::channel(LinkMode::Pass);
        let link = Self {
            addr,
            name: name.to_string(),
            mode: Arc::new(tx),
            counts: Arc::default(),
        };
        let accept = link.clone();
        tokio::spawn(async move {
            while let Ok((inbound, _)) = listener.accept().await {
                let link = accept.clone();
                let target = target.clone();
                tokio::spawn(async move { link.serve(inbound, &target).await });
            }
        });
        Ok(link)
    }

    /// Switches the link to `mode`.
    pub fn set(&self, mode: LinkMode) {
        self.mode.send_replace(mode);
    }

    /// The link's mode now.
    pub fn mode(&self) -> LinkMode {
        *self.mode.borrow()
    }

    /// What it has carried so far.
    pub fn counts(&self) -> LinkCounts {
        self.counts.lock().map(|c| *c).unwrap_or_default()
    }

    fn count(&self, f: impl FnOnce(&mut LinkCounts)) {
        if let Ok(mut c) = self.counts.lock() {
            f(&mut c);
        }
    }

    async fn serve(&self, inbound: TcpStream, target: &str) {
        if self.mode() == LinkMode::Cut {
            self.count(|c| c.cut += 1);
            return;
        }
        let Ok(outbound) = TcpStream::connect(target).await else {
            return;
        };
        let _ = (inbound.set_nodelay(true), outbound.set_nodelay(true));
        self.count(|c| c.connections += 1);
        let (ri, wi) = inbound.into_split();
        let (ro, wo) = outbound.into_split();
        let mut cut = self.mode.subscribe();
        tokio::select! {
            _ = self.pump(ri, wo) => {}
            _ = self.pump(ro, wi) => {}
            _ = cut.wait_for(|m| *m == LinkMode::Cut) => self.count(|c| c.cut += 1),
        }
    }

    /// Copies `from` to `to` chunk by chunk, as the mode says, until either side closes.
    async fn pump(
        &self,
        mut from: tokio::net::tcp::OwnedReadHalf,
        mut to: tokio::net::tcp::OwnedWriteHalf,
    ) {
        let mut mode = self.mode.subscribe();
        let mut buf = vec![0u8; 64 * 1024];
        loop {
            // A dropping link reads nothing: the peer's sends back up as if lost.
            if mode.wait_for(|m| *m != LinkMode::Drop).await.is_err() {
                return;
            }
            let n = match from.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            let now = *mode.borrow();
            if let LinkMode::Slow(d) = now {
                tokio::time::sleep(d).await;
            }
            if mode.wait_for(|m| *m != LinkMode::Drop).await.is_err() {
                return;
            }
            if to.write_all(&buf[..n]).await.is_err() {
                return;
            }
            self.count(|c| c.bytes += n as u64);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    async fn echo_server() -> std::net::SocketAddr {
        let l = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let addr = l.local_addr().expect("addr");
        tokio::spawn(async move {
            while let Ok((mut s, _)) = l.accept().await {
                tokio::spawn(async move {
                    let mut b = [0u8; 1024];
                    while let Ok(n) = s.read(&mut b).await {
                        if n == 0 || s.write_all(&b[..n]).await.is_err() {
                            return;
                        }
                    }
                });
            }
        });
        addr
    }

    async fn round_trip(s: &mut TcpStream) -> std::io::Result<Vec<u8>> {
        s.write_all(b"ping").await?;
        let mut b = [0u8; 4];
        s.read_exact(&mut b).await?;
        Ok(b.to_vec())
    }

    #[tokio::test]
    async fn a_link_passes_slows_holds_and_cuts_then_heals() {
        let run = async {
            let link = Link::start("a→b", echo_server().await.to_string())
                .await
                .expect("proxy");
            let mut s = TcpStream::connect(link.addr).await.expect("connect");
            assert_eq!(round_trip(&mut s).await.expect("pass"), b"ping");

            link.set(LinkMode::Slow(Duration::from_millis(150)));
            let t = Instant::now();
            assert_eq!(round_trip(&mut s).await.expect("slow"), b"ping");
            // Held once each way.
            assert!(
                t.elapsed() >= Duration::from_millis(300),
                "{:?}",
                t.elapsed()
            );

            link.set(LinkMode::Drop);
            let held = tokio::time::timeout(Duration::from_millis(300), round_trip(&mut s)).await;
            assert!(held.is_err(), "a dropping link answered");
            link.set(LinkMode::Pass);
            // What was held arrives once healed (the earlier ping's echo, then this one's).
            let mut b = [0u8; 4];
            s.read_exact(&mut b).await.expect("healed");
            assert_eq!(&b, b"ping");

            link.set(LinkMode::Cut);
            let mut b = [0u8; 1];
            let closed = tokio::time::timeout(Duration::from_secs(2), s.read(&mut b)).await;
            assert!(matches!(closed, Ok(Ok(0)) | Ok(Err(_))), "{closed:?}");
            let mut fresh = TcpStream::connect(link.addr).await.expect("connect");
            assert!(round_trip(&mut fresh).await.is_err(), "a cut link served");
            link.set(LinkMode::Pass);
            let mut again = TcpStream::connect(link.addr).await.expect("connect");
            assert_eq!(round_trip(&mut again).await.expect("healed"), b"ping");
            let c = link.counts();
            assert!(c.cut >= 2 && c.connections >= 2, "{c:?}");
        };
        tokio::time::timeout(Duration::from_secs(20), run)
            .await
            .expect("in time");
    }
}
