//! Reconnect delays: exponential backoff with full jitter (AWS's "full jitter": a uniform draw
//! in [0, cap]), each client drawing from its own seeded source so that many clients started
//! together do not retry in lock step.

use std::time::Duration;

use buoy_base::draw::SplitMix;

/// Exponential backoff with full jitter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Backoff {
    /// First delay cap.
    pub initial: Duration,
    /// Largest delay.
    pub max: Duration,
    /// Give up after this long of consecutive failures.
    pub give_up_after: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(50),
            max: Duration::from_secs(2),
            give_up_after: Duration::from_secs(60),
        }
    }
}

impl Backoff {
    /// The cap of retry `attempt` (0-based): min(max, initial·2^attempt).
    pub fn cap(&self, attempt: u32) -> Duration {
        self.initial
            .saturating_mul(1u32 << attempt.min(20))
            .min(self.max)
    }

    /// The delay before retry `attempt`: uniform in [0, [`cap`](Self::cap)].
    pub fn delay(&self, attempt: u32, jitter: &mut Jitter) -> Duration {
        self.cap(attempt).mul_f64(jitter.0.next_unit())
    }
}

/// A client's own source of jitter.
#[derive(Clone, Debug)]
pub struct Jitter(SplitMix);

impl Jitter {
    /// Jitter for the client identified by `client` (an actor id, a shard index, …) within
    /// `purpose` (a constant per call site): different clients, and one client's different
    /// connections, draw different delays.
    pub fn new(purpose: u64, client: u64) -> Self {
        Self(SplitMix::new(
            purpose ^ client.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_stay_under_a_cap_that_doubles_to_the_maximum() {
        let b = Backoff::default();
        assert_eq!(b.cap(0), Duration::from_millis(50));
        assert_eq!(b.cap(3), Duration::from_millis(400));
        assert_eq!(b.cap(30), Duration::from_secs(2));
        let mut j = Jitter::new(1, 0);
        for attempt in 0..12 {
            assert!(b.delay(attempt, &mut j) <= b.cap(attempt));
        }
    }

    #[test]
    fn clients_do_not_retry_in_lock_step() {
        let b = Backoff::default();
        let draws = |client| {
            let mut j = Jitter::new(7, client);
            (0..5).map(|a| b.delay(a, &mut j)).collect::<Vec<_>>()
        };
        assert_ne!(draws(0), draws(1));
        assert_eq!(draws(3), draws(3), "a client's delays are reproducible");
    }
}
