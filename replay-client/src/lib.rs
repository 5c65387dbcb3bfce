//! `buoy-replay-client`: [`ReplayClient`], what actors and the learner use to talk to one or more replay shards;
//! a crate of its own so that clients do not link the server.
//!
//! - Writers: an [`InsertWriter`] streams batches to the shard picked by the actor id, keeps
//!   every batch until the server has acknowledged it (bounded by `max_in_flight`, which is the
//!   back-pressure), and on `UNAVAILABLE` reconnects with exponential backoff and jitter and
//!   resends what was not acknowledged, in order. Any other error is returned at once.
//! - Samplers: a [`SampleStream`] keeps one server stream per shard, each prefetching into a
//!   bounded channel, and draws each batch from a shard chosen in proportion to the shards'
//!   sizes (refreshed from `Info` by a task of its own). A shard that stops answering counts as
//!   empty until it answers again, and a draw does not wait long for a silent shard: a hung
//!   shard costs only its own share of the batches.
//! - Unary calls retry on `UNAVAILABLE` the same way.
//! - A call cut off by its connection (the server went away mid-call) counts as `UNAVAILABLE`
//!   ([`retryable`]), whatever code the transport gave it.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use buoy_base::draw::SplitMix;
pub use buoy_net::backoff::Backoff;
use buoy_net::backoff::Jitter;
use buoy_net::channel::{AuthChannel, ChannelOptions, Channels};
use buoy_proto::{MAX_MESSAGE_BYTES, ProtoError, Transitions, wire};
use tokio::sync::mpsc;
use tonic::Code;

type Grpc = wire::replay_client::ReplayClient<AuthChannel>;

/// `status` as this client acts on it. A call whose connection went away under it fails with
/// a status made here from the transport error (it carries that error as its source; a
/// server's status never does): tonic gives it `CANCELLED` ("connection was not ready"),
/// `UNKNOWN` ("h2 protocol error: error reading a body") or `INTERNAL` (a GOAWAY mid-call).
/// That is `UNAVAILABLE`, retried like a refused connection. Anything a server sent is left as
/// it is.
pub fn retryable(status: tonic::Status) -> tonic::Status {
    let cut_off = matches!(
        status.code(),
        Code::Cancelled | Code::Unknown | Code::Internal
    ) && std::error::Error::source(&status).is_some();
    if cut_off {
        tonic::Status::unavailable(format!("connection lost: {}", status.message()))
    } else {
        status
    }
}

/// Jitter purposes: each kind of retry loop draws from its own sequence.
const UNARY: u64 = 0x9E37_79B9_7F4A_7C15;
const WRITER: u64 = 0x2545_F491_4F6C_DD1D;
const FEED: u64 = 0xDA3E_39CB_94B9_5BDB;
const SHARD_PICK: u64 = 0x5851_F42D_4C95_7F2D;

/// What a replay client can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ReplayClientError {
    /// The server refused the call (anything but a retried `UNAVAILABLE`).
    #[error("replay {endpoint}: {status}")]
    Rpc {
        /// The shard.
        endpoint: String,
        /// What it said.
        status: tonic::Status,
    },
    /// No replay endpoints were given.
    #[error("replay client: no replay endpoints")]
    NoEndpoints,
    /// Bad client settings (endpoint URL, token, TLS files).
    #[error("replay client")]
    Settings(#[from] buoy_net::NetError),
    /// A batch whose message is over the limit both ends set: refused here, before it is sent
    /// (the transport would reset the stream, which looks like a lost connection and is
    /// retried).
    #[error(
        "replay {endpoint}: a batch of {rows} rows is {bytes} bytes encoded, over the \
         {limit}-byte message limit; send fewer rows per batch"
    )]
    TooLarge {
        /// The shard.
        endpoint: String,
        /// Rows in the batch.
        rows: usize,
        /// Its encoded size.
        bytes: usize,
        /// `buoy_proto::MAX_MESSAGE_BYTES`.
        limit: usize,
    },
    /// A reply that does not decode.
    #[error("replay {endpoint}: malformed reply: {reason}")]
    Malformed {
        /// The shard.
        endpoint: String,
        /// What is wrong.
        reason: Malformed,
    },
}

/// What is wrong with a sampled batch from the wire.
#[derive(Debug, thiserror::Error)]
pub enum Malformed {
    /// The reply has no batch.
    #[error("missing batch")]
    MissingBatch,
    /// The batch's columns do not decode.
    #[error(transparent)]
    Transitions(#[from] ProtoError),
    /// Keys, probabilities or weights of another length than the rows.
    #[error("{keys} keys, {probabilities} probabilities and {weights} weights for {rows} rows")]
    Columns {
        /// Rows in the batch.
        rows: usize,
        /// Keys sent.
        keys: usize,
        /// Probabilities sent.
        probabilities: usize,
        /// Weights sent.
        weights: usize,
    },
}

impl ReplayClientError {
    /// The gRPC code, when the server answered.
    pub fn code(&self) -> Option<Code> {
        match self {
            Self::Rpc { status, .. } => Some(status.code()),
            _ => None,
        }
    }
}

/// Client settings.
#[derive(Clone, Debug, Default)]
pub struct ClientOptions {
    /// Shard addresses (`http://host:port`, or `https://` with TLS).
    pub endpoints: Vec<String>,
    /// Bearer token sent on every call.
    pub auth_token: Option<String>,
    /// CA certificate (PEM) that signed the servers' certificates; enables TLS.
    pub tls_ca: Option<PathBuf>,
    /// Client certificate and key (PEM) for mutual TLS.
    pub tls_identity: Option<(PathBuf, PathBuf)>,
    /// Server name to verify (defaults to the endpoint's host).
    pub tls_domain: Option<String>,
    /// Retry policy for `UNAVAILABLE`.
    pub backoff: Backoff,
    /// Identifies this client among many (an actor id): seeds its backoff jitter, so clients
    /// that lost a server together do not retry in lock step.
    pub client_id: u64,
}

#[derive(Clone, Debug)]
struct Shard {
    endpoint: String,
    grpc: Grpc,
}

/// A client of one or more replay shards. Cheap to clone.
#[derive(Clone, Debug)]
pub struct ReplayClient {
    shards: Vec<Shard>,
    backoff: Backoff,
    client_id: u64,
}

impl ReplayClient {
    /// A client of `opts.endpoints`. Connections are made lazily, so servers may start later;
    /// calls to a server that is not up fail with `UNAVAILABLE` and are retried.
    pub fn new(opts: &ClientOptions) -> Result<Self, ReplayClientError> {
        if opts.endpoints.is_empty() {
            return Err(ReplayClientError::NoEndpoints);
        }
        let channels = Channels::new(&ChannelOptions {
            auth_token: opts.auth_token.clone(),
            tls_ca: opts.tls_ca.clone(),
            tls_identity: opts.tls_identity.clone(),
            tls_domain: opts.tls_domain.clone(),
            ..ChannelOptions::default()
        })?;
        let shards = opts
            .endpoints
            .iter()
            .map(|url| {
                let grpc = wire::replay_client::ReplayClient::new(channels.lazy(url)?)
                    .max_decoding_message_size(MAX_MESSAGE_BYTES)
                    .max_encoding_message_size(MAX_MESSAGE_BYTES);
                Ok(Shard {
                    endpoint: url.clone(),
                    grpc,
                })
            })
            .collect::<Result<Vec<_>, ReplayClientError>>()?;
        Ok(Self {
            shards,
            backoff: opts.backoff,
            client_id: opts.client_id,
        })
    }

    /// Jitter for one retry loop of this client against `shard`.
    fn jitter(&self, purpose: u64, shard: usize) -> Jitter {
        Jitter::new(purpose ^ shard as u64, self.client_id)
    }

    /// Number of shards.
    pub fn shards(&self) -> usize {
        self.shards.len()
    }

    /// The shard a writer with `actor_id` uses.
    pub fn shard_for_actor(&self, actor_id: u64) -> usize {
        (actor_id % self.shards.len() as u64) as usize
    }

    fn rpc_error(&self, shard: usize, status: tonic::Status) -> ReplayClientError {
        ReplayClientError::Rpc {
            endpoint: self.shards[shard].endpoint.clone(),
            status,
        }
    }

    /// Runs a unary call against `shard`, retrying `UNAVAILABLE` with backoff.
    async fn unary<R, F, Fut>(&self, shard: usize, mut call: F) -> Result<R, ReplayClientError>
    where
        F: FnMut(Grpc) -> Fut,
        Fut: Future<Output = Result<tonic::Response<R>, tonic::Status>>,
    {
        let started = tokio::time::Instant::now();
        let mut jitter = self.jitter(UNARY, shard);
        for attempt in 0.. {
            match call(self.shards[shard].grpc.clone())
                .await
                .map_err(retryable)
            {
                Ok(r) => return Ok(r.into_inner()),
                Err(s)
                    if s.code() == Code::Unavailable
                        && started.elapsed() < self.backoff.give_up_after =>
                {
                    tracing::debug!(endpoint = %self.shards[shard].endpoint, attempt, "replay unavailable, retrying");
                    tokio::time::sleep(self.backoff.delay(attempt, &mut jitter)).await;
                }
                Err(s) => return Err(self.rpc_error(shard, s)),
            }
        }
        unreachable!("the retry loop only ends by returning")
    }

    /// `Info` of one shard.
    pub async fn info(&self, shard: usize) -> Result<wire::InfoResponse, ReplayClientError> {
        self.unary(
            shard,
            |mut g| async move { g.info(wire::InfoRequest {}).await },
        )
        .await
    }

    /// Asks one shard to checkpoint now.
    pub async fn checkpoint(
        &self,
        shard: usize,
    ) -> Result<wire::CheckpointResponse, ReplayClientError> {
        self.unary(shard, |mut g| async move {
            g.checkpoint(wire::CheckpointRequest {}).await
        })
        .await
    }

    /// New priorities for keys of one shard drawn from its table incarnation `table_epoch`
    /// (as returned in [`SampledBatch::shard`] and [`SampledBatch::table_epoch`]; 0 = any).
    /// Keys the shard no longer holds, or holds from another incarnation, come back as
    /// `missing` and change nothing.
    pub async fn update_priorities(
        &self,
        shard: usize,
        table_epoch: u64,
        keys: Vec<u64>,
        priorities: Vec<f64>,
    ) -> Result<wire::UpdatePrioritiesResponse, ReplayClientError> {
        self.unary(shard, |mut g| {
            let req = wire::UpdatePrioritiesRequest {
                keys: keys.clone(),
                priorities: priorities.clone(),
                table_epoch,
            };
            async move { g.update_priorities(req).await }
        })
        .await
    }

    /// A writer for `actor_id`'s shard with at most `max_in_flight` unacknowledged batches.
    pub fn writer(&self, actor_id: u64, max_in_flight: usize) -> InsertWriter {
        InsertWriter {
            client: self.clone(),
            shard: self.shard_for_actor(actor_id),
            max_in_flight: max_in_flight.max(1),
            pending: VecDeque::new(),
            stream: None,
            jitter: self.jitter(WRITER ^ actor_id, self.shard_for_actor(actor_id)),
        }
    }

    /// Streams batches of `batch_size` from every shard, prefetching `prefetch` batches per
    /// shard; each batch may wait `timeout` for the rate limiter.
    ///
    /// Each shard is asked for `prefetch` batches per `Sample` call, so at most 2·`prefetch`
    /// are drawn ahead of the consumer (the received ones waiting here, the rest of the call
    /// in flight). One unbounded call would let HTTP/2's flow-control window (2 MiB per
    /// stream) set the lead instead: hundreds of batches drawn seconds before they are used,
    /// counted by the rate limiter as consumed and carrying stale priorities.
    pub async fn sample_stream(
        &self,
        batch_size: u32,
        prefetch: usize,
        timeout: Duration,
    ) -> Result<SampleStream, ReplayClientError> {
        let mut feeds = Vec::with_capacity(self.shards.len());
        for shard in 0..self.shards.len() {
            let (tx, rx) = mpsc::channel(prefetch.max(1));
            let client = self.clone();
            let chunk = prefetch.clamp(1, u32::MAX as usize) as u32;
            tokio::spawn(async move {
                client
                    .feed_shard(shard, batch_size, chunk, timeout, tx)
                    .await
            });
            feeds.push(rx);
        }
        let (sizes, refresher) = SampleStream::start_sizes(self).await;
        Ok(SampleStream {
            feeds,
            sizes,
            refresher,
            rng: SplitMix::new(SHARD_PICK ^ self.client_id),
        })
    }

    /// One batch of `batch_size` from shard `shard` (one `Sample` call, waiting at most
    /// `timeout` for the rate limiter): what a caller that must choose the moment of every draw
    /// uses (a deterministic learner) instead of a prefetching stream.
    pub async fn sample_once(
        &self,
        shard: usize,
        batch_size: u32,
        timeout: Duration,
    ) -> Result<SampledBatch, ReplayClientError> {
        let s = self.shards.get(shard).ok_or_else(|| {
            self.rpc_error(
                0,
                tonic::Status::invalid_argument(format!("no shard {shard}")),
            )
        })?;
        let req = wire::SampleRequest {
            batch_size,
            num_batches: 1,
            timeout_ms: timeout.as_millis().clamp(1, u128::from(u32::MAX)) as u32,
        };
        let status = match s.grpc.clone().sample(req).await {
            Ok(resp) => match resp.into_inner().message().await {
                Ok(Some(b)) => {
                    return SampledBatch::from_wire(shard, b).map_err(|reason| {
                        ReplayClientError::Malformed {
                            endpoint: s.endpoint.clone(),
                            reason,
                        }
                    });
                }
                Ok(None) => tonic::Status::unavailable("sample stream ended"),
                Err(st) => retryable(st),
            },
            Err(st) => retryable(st),
        };
        Err(self.rpc_error(shard, status))
    }

    /// Keeps one shard's batches coming, `chunk` per `Sample` call, reconnecting on
    /// `UNAVAILABLE`, until the consumer goes away or a non-retryable error is delivered.
    async fn feed_shard(
        &self,
        shard: usize,
        batch_size: u32,
        chunk: u32,
        timeout: Duration,
        tx: mpsc::Sender<Result<SampledBatch, ReplayClientError>>,
    ) {
        let timeout_ms = timeout.as_millis().clamp(1, u128::from(u32::MAX)) as u32;
        let mut jitter = self.jitter(FEED, shard);
        let mut attempt = 0;
        let mut failing_since = None;
        loop {
            let req = wire::SampleRequest {
                batch_size,
                num_batches: chunk,
                timeout_ms,
            };
            let status = match self.shards[shard].grpc.clone().sample(req).await {
                Ok(resp) => {
                    let mut stream = resp.into_inner();
                    let mut received = 0;
                    loop {
                        match stream.message().await {
                            Ok(Some(b)) => {
                                received += 1;
                                attempt = 0;
                                failing_since = None;
                                let item = SampledBatch::from_wire(shard, b).map_err(|reason| {
                                    ReplayClientError::Malformed {
                                        endpoint: self.shards[shard].endpoint.clone(),
                                        reason,
                                    }
                                });
                                if tx.send(item).await.is_err() {
                                    return;
                                }
                            }
                            // The call delivered all it was asked for: ask again.
                            Ok(None) if received == chunk => break tonic::Status::ok(""),
                            Ok(None) => break tonic::Status::unavailable("sample stream ended"),
                            Err(s) => break retryable(s),
                        }
                    }
                }
                Err(s) => retryable(s),
            };
            if status.code() == Code::Ok {
                continue;
            }
            let since = *failing_since.get_or_insert_with(tokio::time::Instant::now);
            if status.code() != Code::Unavailable || since.elapsed() >= self.backoff.give_up_after {
                let _ = tx.send(Err(self.rpc_error(shard, status))).await;
                return;
            }
            tokio::time::sleep(self.backoff.delay(attempt, &mut jitter)).await;
            attempt += 1;
        }
    }
}

/// One sampled batch and where it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledBatch {
    /// The shard it was drawn from (for [`ReplayClient::update_priorities`]).
    pub shard: usize,
    /// The rows.
    pub transitions: Transitions,
    /// Keys on that shard.
    pub keys: Vec<u64>,
    /// Draw probabilities.
    pub probability: Vec<f64>,
    /// Importance weights (with the server's β).
    pub weight: Vec<f32>,
    /// Items the shard held when the batch was drawn (N of the importance weights).
    pub table_size: u64,
    /// The shard's table incarnation the keys belong to.
    pub table_epoch: u64,
    /// Whether the shard samples by priority.
    pub prioritized: bool,
}

impl SampledBatch {
    fn from_wire(shard: usize, b: wire::SampledBatch) -> Result<Self, Malformed> {
        let t = Transitions::try_from(b.batch.ok_or(Malformed::MissingBatch)?)?;
        let rows = t.rows();
        if b.keys.len() != rows || b.probability.len() != rows || b.weight.len() != rows {
            return Err(Malformed::Columns {
                rows,
                keys: b.keys.len(),
                probabilities: b.probability.len(),
                weights: b.weight.len(),
            });
        }
        Ok(Self {
            shard,
            transitions: t,
            keys: b.keys,
            probability: b.probability,
            weight: b.weight,
            table_size: b.table_size,
            table_epoch: b.table_epoch,
            prioritized: b.prioritized,
        })
    }
}

/// Batches from all shards, mixed in proportion to the shards' sizes.
#[derive(Debug)]
pub struct SampleStream {
    feeds: Vec<mpsc::Receiver<Result<SampledBatch, ReplayClientError>>>,
    /// Each shard's size as its `Info` last said, 0 while it does not answer; kept by the
    /// refresher task, which the stream stops when dropped.
    sizes: Arc<[AtomicU64]>,
    refresher: tokio::task::JoinHandle<()>,
    rng: SplitMix,
}

impl Drop for SampleStream {
    fn drop(&mut self) {
        self.refresher.abort();
    }
}

impl SampleStream {
    /// Sizes are re-read from `Info` this often (so the mix follows the shards as they fill).
    const REFRESH_AFTER: Duration = Duration::from_millis(500);
    /// While a shard was last seen empty or silent, sizes are re-read this often: until then
    /// every draw goes to the shards that had items.
    const REFRESH_EMPTY_AFTER: Duration = Duration::from_millis(20);
    /// How long a shard's `Info` may take before the shard counts as silent (size 0: not drawn
    /// from until it answers again: a stopped or stalled shard costs only its own share).
    const INFO_PATIENCE: Duration = Duration::from_millis(200);
    /// How long a draw waits for the shard it picked before it takes the first batch any
    /// other shard has ready (a shard that hangs between two refreshes).
    const FEED_PATIENCE: Duration = Duration::from_millis(100);

    /// Every shard's size, asked concurrently, each within [`INFO_PATIENCE`](Self::INFO_PATIENCE)
    /// (0 for a shard that does not answer); whether any was 0.
    async fn read_sizes(client: &ReplayClient, sizes: &[AtomicU64]) -> bool {
        let asks: Vec<_> = (0..sizes.len())
            .map(|shard| {
                let client = client.clone();
                tokio::spawn(async move {
                    tokio::time::timeout(Self::INFO_PATIENCE, client.info(shard))
                        .await
                        .ok()
                        .and_then(Result::ok)
                        .map(|i| i.size)
                })
            })
            .collect();
        let mut empty = false;
        for (shard, ask) in asks.into_iter().enumerate() {
            let size = ask.await.ok().flatten().unwrap_or(0);
            sizes[shard].store(size, Ordering::Relaxed);
            empty |= size == 0;
        }
        empty
    }

    /// The sizes now and the task that keeps them (none needed for one shard).
    async fn start_sizes(client: &ReplayClient) -> (Arc<[AtomicU64]>, tokio::task::JoinHandle<()>) {
        let n = client.shards.len();
        let sizes: Arc<[AtomicU64]> = (0..n).map(|_| AtomicU64::new(1)).collect();
        if n == 1 {
            return (sizes, tokio::spawn(async {}));
        }
        let mut empty = Self::read_sizes(client, &sizes).await;
        let (client, kept) = (client.clone(), sizes.clone());
        let refresher = tokio::spawn(async move {
            loop {
                tokio::time::sleep(if empty {
                    Self::REFRESH_EMPTY_AFTER
                } else {
                    Self::REFRESH_AFTER
                })
                .await;
                empty = Self::read_sizes(&client, &kept).await;
            }
        });
        (sizes, refresher)
    }

    /// The next batch: from a shard picked in proportion to the sizes, or, when that shard has
    /// none within [`FEED_PATIENCE`](Self::FEED_PATIENCE), the first any shard has. A shard's
    /// non-retryable error is returned once and ends that shard.
    pub async fn next(&mut self) -> Option<Result<SampledBatch, ReplayClientError>> {
        let shard = if self.feeds.len() == 1 {
            0
        } else {
            let sizes: Vec<u64> = self
                .sizes
                .iter()
                .map(|s| s.load(Ordering::Relaxed))
                .collect();
            let total: u64 = sizes.iter().sum::<u64>().max(1);
            let mut pick = ((self.rng.next_unit() * total as f64) as u64).min(total - 1);
            let mut chosen = 0;
            for (i, &s) in sizes.iter().enumerate() {
                if pick < s {
                    chosen = i;
                    break;
                }
                pick -= s;
            }
            chosen
        };
        if self.feeds.len() == 1 {
            return self.feeds[0].recv().await;
        }
        if let Ok(r) = tokio::time::timeout(Self::FEED_PATIENCE, self.feeds[shard].recv()).await {
            return r;
        }
        loop {
            let mut open = false;
            for feed in &mut self.feeds {
                match feed.try_recv() {
                    Ok(b) => return Some(b),
                    Err(mpsc::error::TryRecvError::Empty) => open = true,
                    Err(mpsc::error::TryRecvError::Disconnected) => {}
                }
            }
            if !open {
                return None;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    }
}

/// A batched insert stream to one shard with acknowledgement tracking (see the module docs).
#[derive(Debug)]
pub struct InsertWriter {
    client: ReplayClient,
    shard: usize,
    max_in_flight: usize,
    /// Sent (or to be sent) and not yet acknowledged, oldest first.
    pending: VecDeque<wire::TransitionBatch>,
    stream: Option<(
        mpsc::Sender<wire::TransitionBatch>,
        tonic::Streaming<wire::InsertAck>,
    )>,
    jitter: Jitter,
}

impl InsertWriter {
    /// Batches sent but not yet acknowledged.
    pub fn in_flight(&self) -> usize {
        self.pending.len()
    }

    async fn open(&mut self) -> Result<(), tonic::Status> {
        let (tx, rx) = mpsc::channel(self.max_in_flight + 1);
        for b in &self.pending {
            // The channel holds max_in_flight + 1, and pending never exceeds max_in_flight.
            let _ = tx.try_send(b.clone());
        }
        let outbound = tokio_stream::wrappers::ReceiverStream::new(rx);
        let acks = self.client.shards[self.shard]
            .grpc
            .clone()
            .insert(outbound)
            .await
            .map_err(retryable)?
            .into_inner();
        self.stream = Some((tx, acks));
        Ok(())
    }

    /// Handles a stream failure: `Ok` when it is worth retrying after the backoff.
    async fn recover(
        &mut self,
        status: tonic::Status,
        attempt: &mut u32,
        since: tokio::time::Instant,
    ) -> Result<(), ReplayClientError> {
        self.stream = None;
        let status = retryable(status);
        if status.code() == Code::Unavailable && since.elapsed() < self.client.backoff.give_up_after
        {
            tracing::debug!(endpoint = %self.client.shards[self.shard].endpoint, attempt = *attempt, pending = self.pending.len(), "insert stream lost, resending");
            tokio::time::sleep(self.client.backoff.delay(*attempt, &mut self.jitter)).await;
            *attempt += 1;
            return Ok(());
        }
        if status.code() == Code::InvalidArgument {
            // The server refused the oldest unacknowledged batch; the rest are resent later.
            self.pending.pop_front();
        }
        Err(self.client.rpc_error(self.shard, status))
    }

    /// Waits for acknowledgements until at most `keep` batches are in flight.
    async fn drain_to(&mut self, keep: usize) -> Result<Vec<wire::InsertAck>, ReplayClientError> {
        let since = tokio::time::Instant::now();
        let mut attempt = 0;
        let mut acks = Vec::new();
        while self.pending.len() > keep {
            if self.stream.is_none()
                && let Err(s) = self.open().await
            {
                self.recover(s, &mut attempt, since).await?;
                continue;
            }
            let Some((_, incoming)) = self.stream.as_mut() else {
                continue;
            };
            match incoming.message().await {
                Ok(Some(ack)) => {
                    self.pending.pop_front();
                    acks.push(ack);
                }
                Ok(None) => {
                    self.recover(
                        tonic::Status::unavailable("insert stream closed"),
                        &mut attempt,
                        since,
                    )
                    .await?
                }
                Err(s) => self.recover(s, &mut attempt, since).await?,
            }
        }
        Ok(acks)
    }

    /// Queues `batch` for the shard; waits for acknowledgements while `max_in_flight` batches
    /// are outstanding. Returns the acknowledgements received meanwhile.
    pub async fn send(
        &mut self,
        batch: &Transitions,
    ) -> Result<Vec<wire::InsertAck>, ReplayClientError> {
        let msg = wire::TransitionBatch::from(batch);
        let bytes = prost::Message::encoded_len(&msg);
        if bytes > MAX_MESSAGE_BYTES {
            return Err(ReplayClientError::TooLarge {
                endpoint: self.client.shards[self.shard].endpoint.clone(),
                rows: batch.rows(),
                bytes,
                limit: MAX_MESSAGE_BYTES,
            });
        }
        let acks = self.drain_to(self.max_in_flight - 1).await?;
        self.pending.push_back(msg.clone());
        match &self.stream {
            // Opening a stream sends everything pending, this batch included.
            None => {
                if let Err(s) = self.open().await
                    && s.code() != Code::Unavailable
                {
                    self.stream = None;
                    return Err(self.client.rpc_error(self.shard, s));
                }
            }
            Some((tx, _)) => {
                if tx.send(msg).await.is_err() {
                    // The stream is gone; the batch is in `pending` and goes out on the next one.
                    self.stream = None;
                }
            }
        }
        Ok(acks)
    }

    /// Waits until every queued batch is acknowledged.
    pub async fn flush(&mut self) -> Result<Vec<wire::InsertAck>, ReplayClientError> {
        self.drain_to(0).await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_call_cut_off_by_its_connection_is_retried_and_a_servers_answer_is_kept() {
        // As tonic makes them from hyper's errors: a status with the transport error as its
        // source.
        let cut = |code: Code| {
            let mut s = tonic::Status::new(code, "h2 protocol error");
            s.set_source(Arc::new(std::io::Error::new(
                std::io::ErrorKind::BrokenPipe,
                "connection was not ready",
            )));
            s
        };
        let lost = std::io::Error::new(std::io::ErrorKind::BrokenPipe, "broken pipe");
        assert_eq!(
            retryable(tonic::Status::from_error(Box::new(lost))).code(),
            Code::Unavailable
        );
        for code in [Code::Unknown, Code::Cancelled, Code::Internal] {
            let s = retryable(cut(code));
            assert_eq!(s.code(), Code::Unavailable, "{code:?}");
            assert!(s.message().starts_with("connection lost: "), "{s}");
        }
        for sent in [
            tonic::Status::cancelled("the client went away"),
            tonic::Status::unknown("a handler's error"),
            tonic::Status::internal("replay table lock poisoned"),
            tonic::Status::invalid_argument("bad batch"),
            tonic::Status::deadline_exceeded("rate limiter"),
        ] {
            let code = sent.code();
            assert_eq!(retryable(sent).code(), code);
        }
    }
}
