//! The one stop signal of a process or a component: a cloneable handle that is triggered once
//! and observed many times, both by async tasks ([`Stop::wait`]) and by synchronous loops
//! ([`Stop::is_triggered`]); [`Stop::on_os_signal`] triggers it on SIGINT or SIGTERM.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use tokio::sync::Notify;

#[derive(Debug, Default)]
struct Inner {
    fired: AtomicBool,
    notify: Notify,
}

/// A stop signal. Cheap to clone; every clone sees the same trigger.
#[derive(Clone, Debug, Default)]
pub struct Stop(Arc<Inner>);

impl Stop {
    /// Not triggered.
    pub fn new() -> Self {
        Self::default()
    }

    /// Triggers the signal (idempotent).
    pub fn trigger(&self) {
        self.0.fired.store(true, Ordering::SeqCst);
        self.0.notify.notify_waiters();
    }

    /// Whether it was triggered. Cost: one atomic load.
    pub fn is_triggered(&self) -> bool {
        self.0.fired.load(Ordering::SeqCst)
    }

    /// Resolves once the signal is triggered (at once if it already was).
    pub async fn wait(&self) {
        loop {
            let notified = self.0.notify.notified();
            if self.is_triggered() {
                return;
            }
            notified.await;
        }
    }

    /// A future that resolves when triggered, owning its handle (for `'static` shutdown
    /// arguments).
    pub fn waiter(&self) -> impl Future<Output = ()> + Send + 'static {
        let me = self.clone();
        async move { me.wait().await }
    }

    /// A signal triggered by the process's SIGINT or SIGTERM. Starts a small thread with its
    /// own runtime, so synchronous programs (the local launcher, the experiment) can use it.
    pub fn on_os_signal() -> Self {
        let stop = Self::new();
        let s = stop.clone();
        let (installed_tx, installed) = std::sync::mpsc::channel();
        let started = std::thread::Builder::new()
            .name("buoy-signals".into())
            .spawn(move || {
                let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                else {
                    return;
                };
                rt.block_on(async move {
                    let signal = os_signal();
                    let _ = installed_tx.send(());
                    signal.await;
                });
                s.trigger();
            });
        match started {
            // Return once the handlers are in place, so no early signal is lost.
            Ok(_) => {
                let _ = installed.recv_timeout(std::time::Duration::from_secs(5));
            }
            Err(e) => {
                tracing::warn!(error = %buoy_base::Chain(&e), "cannot watch for SIGINT/SIGTERM")
            }
        }
        stop
    }
}

/// A future that resolves when the process gets SIGINT or SIGTERM, or when the launcher that
/// started it is gone ([`PARENT_PID_VAR`]). The handlers are installed
/// when this is called (inside a tokio runtime), not when the future is first polled, so a
/// signal that arrives between the call and the first poll is not lost (nor does it kill the
/// process with the default action).
pub fn os_signal() -> impl Future<Output = ()> + Send + 'static {
    #[cfg(unix)]
    let (int, term) = {
        use tokio::signal::unix::{SignalKind, signal};
        (
            signal(SignalKind::interrupt()).ok(),
            signal(SignalKind::terminate()).ok(),
        )
    };
    #[cfg(not(unix))]
    let (int, term) = (None::<()>, None::<()>);
    let gone = launcher_gone();
    async move {
        #[cfg(unix)]
        async fn next(s: Option<tokio::signal::unix::Signal>) {
            match s {
                Some(mut s) => {
                    s.recv().await;
                }
                None => std::future::pending::<()>().await,
            }
        }
        #[cfg(not(unix))]
        async fn next(_: Option<()>) {
            let _ = tokio::signal::ctrl_c().await;
        }
        tokio::select! {
            _ = next(int) => {},
            _ = next(term) => {},
            _ = gone => {},
        }
        tracing::info!("shutdown requested");
    }
}

/// The variable a launcher (`buoy cluster local`, `buoy soak`) sets on every role it starts:
/// its own process id. A role whose parent is no longer that process stops as on SIGTERM
/// ([`os_signal`]): its launcher was killed by a signal it cannot catch, and the role was
/// handed to init.
pub const PARENT_PID_VAR: &str = "BUOY_PARENT_PID";

/// Resolves once this process's parent is not the launcher [`PARENT_PID_VAR`] names (checked
/// every 500 ms); never without the variable. Read when called.
fn launcher_gone() -> impl Future<Output = ()> + Send + 'static {
    let launcher: Option<u32> = std::env::var(PARENT_PID_VAR)
        .ok()
        .and_then(|v| v.parse().ok());
    async move {
        let Some(launcher) = launcher else {
            return std::future::pending().await;
        };
        #[cfg(unix)]
        while std::os::unix::process::parent_id() == launcher {
            tokio::time::sleep(std::time::Duration::from_millis(500)).await;
        }
        #[cfg(not(unix))]
        std::future::pending::<()>().await;
        tracing::warn!(launcher, "the launcher that started this process is gone");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[tokio::test]
    async fn waiters_wake_when_triggered_and_late_waiters_return_at_once() {
        let stop = Stop::new();
        let w = tokio::spawn(stop.waiter());
        tokio::time::sleep(Duration::from_millis(20)).await;
        assert!(!w.is_finished());
        stop.clone().trigger();
        tokio::time::timeout(Duration::from_secs(5), w)
            .await
            .expect("woken")
            .expect("task");
        assert!(stop.is_triggered());
        tokio::time::timeout(Duration::from_secs(5), stop.wait())
            .await
            .expect("already triggered");
    }
}
