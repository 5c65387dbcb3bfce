//! `buoy-base`: the few primitives every buoy crate shares, each defined once: the uniform draw in [0, 1)
//! ([`draw`]), the mean and the percentile ([`stats`]), writes that survive a crash
//! ([`durable`]), the wall clock ([`clock`]) and a process's memory ([`procfs`]). No
//! network, no tensors, no physics.

pub mod clock;
pub mod draw;
pub mod durable;
pub mod procfs;
pub mod stats;
