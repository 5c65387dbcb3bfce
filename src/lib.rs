//! The `buoy` command line's definitions ([`cli`]), a library so that the deployment tests
//! can check every command line the compose file and the Kubernetes manifests run; the
//! binary (`src/main.rs`) dispatches them to the library crates.

pub mod cli;
