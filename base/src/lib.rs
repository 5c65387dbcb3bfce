//! `buoy-base`: the few primitives every buoy crate shares, each defined once: the uniform and
//! normal draws ([`draw`]), the mean and the percentile
//! ([`stats`]), writes that survive a crash ([`durable`]), the wall clock ([`clock`]), a
//! process's memory ([`procfs`]), when updates are due ([`schedule`]), why a role stopped ([`StopReason`]) and what is wrong with a
//! setting ([`InvalidSetting`]). No network, no tensors, no physics.

pub mod clock;
pub mod draw;
pub mod durable;
pub mod procfs;
pub mod schedule;
mod setting;
pub mod stats;
mod stop_reason;

pub use setting::InvalidSetting;
pub use stop_reason::StopReason;

/// An error and its causes on one line, `outer: cause: root cause` (what a log line or a
/// message that outlives the error should say; an error's own message never repeats its
/// source).
pub struct Chain<'a>(pub &'a (dyn std::error::Error + 'a));

impl std::fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)?;
        let mut cause = self.0.source();
        while let Some(c) = cause {
            write!(f, ": {c}")?;
            cause = c.source();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read run/x")]
    struct Outer(#[source] std::io::Error);

    #[test]
    fn a_chain_says_the_error_then_each_cause_once() {
        let e = Outer(std::io::Error::other("permission denied"));
        assert_eq!(e.to_string(), "cannot read run/x");
        assert_eq!(
            Chain(&e).to_string(),
            "cannot read run/x: permission denied"
        );
    }
}
