//! `buoy-base`: the few primitives every buoy crate shares, each defined once: the uniform and
//! normal draws ([`draw`]), the Adam kernel ([`adam`]), the mean and the percentile
//! ([`stats`]), writes that survive a crash ([`durable`]), the wall clock ([`clock`]), a
//! process's memory ([`procfs`]), why a role stopped ([`StopReason`]) and what is wrong with a
//! setting ([`InvalidSetting`]). No network, no tensors, no physics.

pub mod adam;
pub mod clock;
pub mod draw;
pub mod durable;
pub mod procfs;
mod setting;
pub mod stats;
mod stop_reason;

pub use setting::InvalidSetting;
pub use stop_reason::StopReason;
