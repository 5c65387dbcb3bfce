//! `buoy-base`: the few primitives every buoy crate shares, each defined once: the uniform draw in [0, 1)
//! ([`draw`]), the mean and the percentile ([`stats`]), writes that survive a crash
//! ([`durable`]), the wall clock ([`clock`]), a process's memory ([`procfs`]) and why a role
//! stopped ([`StopReason`]). No network, no tensors, no physics.

pub mod clock;
pub mod draw;
pub mod durable;
pub mod procfs;
pub mod stats;
mod stop_reason;

pub use stop_reason::StopReason;
