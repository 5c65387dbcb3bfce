//! The update's two threads: the caller and one helper that spins between the update's joins,
//! so that handing it the second half of a phase costs no wake-up.
//!
//! An update is three fork-joins a few hundred microseconds long with a few microseconds of
//! serial work between them ([`crate::sac::fused`]). A rayon worker that finds no work parks
//! after a few dozen yields, and on a virtual machine waking a parked thread on an idle vCPU
//! took 46–50 µs per join (of an update of about 900 µs on two threads). The helper here
//! spins (`spin_loop`, yielding the core every few dozen spins) for [`UpdateThreads::SPIN`]
//! after each job before it parks, so within an update it is always awake, and a learner that
//! stops updating costs at most that long of one core's time per pause. A job the helper has
//! not taken by the time the caller is done with its own half (the helper parked, or its core
//! busy elsewhere), the caller takes back and runs itself.
//!
//! [`UpdateThreads::join`] runs its first closure on the calling thread and its second on the
//! helper, and returns when both are done: the same split and the same sums as running them
//! one after the other, so a run is reproducible on one thread or two.
#![allow(unsafe_code)]

use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering::SeqCst};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

/// No job; the helper waits.
const IDLE: u8 = 0;
/// A job is posted and not yet finished.
const POSTED: u8 = 1;
/// The helper took the posted job and runs it.
const RUNNING: u8 = 2;
/// The helper finished the job it took.
const DONE: u8 = 3;
/// The helper is to return.
const EXIT: u8 = 4;

/// A posted job: the second closure of a [`UpdateThreads::join`], its lifetime erased. The
/// caller of `join` waits for [`DONE`] before the closure goes out of scope.
type Job = *mut (dyn FnMut() + Send + 'static);

/// What the caller and the helper share.
struct Shared {
    state: AtomicU8,
    job: UnsafeCell<Option<Job>>,
    /// The helper is parked, or about to park: a poster unparks it.
    sleeping: AtomicBool,
    /// A join is in progress (a nested or concurrent one runs its closures in turn).
    busy: AtomicBool,
}

// SAFETY: `job` is written by the caller of `join` only while `state` is IDLE and read by the
// helper only after it saw POSTED (SeqCst on both sides), so the two never touch it at once;
// the closure it points to is `Send`.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// The update's second thread (see the module's text).
pub struct UpdateThreads {
    shared: Arc<Shared>,
    helper: Thread,
    handle: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for UpdateThreads {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UpdateThreads").finish_non_exhaustive()
    }
}

impl UpdateThreads {
    /// How long the helper spins for the next job after finishing one before it parks.
    pub const SPIN: Duration = Duration::from_micros(200);

    /// Starts the helper thread (`name`), which runs `start` first (e.g. to set its
    /// floating-point mode). O(1).
    pub fn new(name: &str, start: fn()) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            state: AtomicU8::new(IDLE),
            job: UnsafeCell::new(None),
            sleeping: AtomicBool::new(false),
            busy: AtomicBool::new(false),
        });
        let theirs = Arc::clone(&shared);
        let handle = thread::Builder::new().name(name.into()).spawn(move || {
            start();
            helper(&theirs);
        })?;
        Ok(Self {
            shared,
            helper: handle.thread().clone(),
            handle: Some(handle),
        })
    }

    /// Runs `a` here and `b` on the helper, side by side; returns both results. A panic in
    /// either is resumed here once both are done. A join inside a join (or from two threads
    /// at once) runs its two closures one after the other here. O(1) besides the closures.
    pub fn join<A, B, RA, RB>(&self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA,
        B: FnOnce() -> RB + Send,
        RB: Send,
    {
        let s = &*self.shared;
        if s.busy
            .compare_exchange(false, true, SeqCst, SeqCst)
            .is_err()
        {
            let ra = a();
            return (ra, b());
        }
        let mut b = Some(b);
        let mut rb = None;
        let mut call = || {
            if let Some(b) = b.take() {
                rb = Some(catch_unwind(AssertUnwindSafe(b)));
            }
        };
        let job: *mut (dyn FnMut() + Send + '_) = &mut call;
        // SAFETY: only the lifetime is erased; the helper is done with `call` (DONE) before
        // this function returns or unwinds (`a`'s panic is caught below).
        let job: Job = unsafe { std::mem::transmute(job) };
        // SAFETY: the state is IDLE (this join holds `busy`), so the helper does not read it.
        unsafe { *s.job.get() = Some(job) };
        s.state.store(POSTED, SeqCst);
        if s.sleeping.load(SeqCst) {
            self.helper.unpark();
        }
        let ra = catch_unwind(AssertUnwindSafe(a));
        if s.state
            .compare_exchange(POSTED, IDLE, SeqCst, SeqCst)
            .is_ok()
        {
            // The helper has not taken it (parked, or its core is elsewhere): run it here.
            // SAFETY: the helper reads the job only after taking it (POSTED to RUNNING).
            unsafe { *s.job.get() = None };
            call();
        } else {
            wait_for(|| s.state.load(SeqCst) == DONE);
            s.state.store(IDLE, SeqCst);
        }
        s.busy.store(false, SeqCst);
        let rb = rb.expect("the helper ran the job");
        match (ra, rb) {
            (Ok(ra), Ok(rb)) => (ra, rb),
            (Err(p), _) | (_, Err(p)) => resume_unwind(p),
        }
    }
}

impl Drop for UpdateThreads {
    fn drop(&mut self) {
        self.shared.state.store(EXIT, SeqCst);
        self.helper.unpark();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Spins on `ready` (a job takes microseconds to milliseconds), yielding the core every few
/// dozen spins in case the other side waits for it (both threads on one core).
fn wait_for(ready: impl Fn() -> bool) {
    let mut n = 0u32;
    while !ready() {
        n = n.wrapping_add(1);
        if n.is_multiple_of(64) {
            thread::yield_now();
        } else {
            std::hint::spin_loop();
        }
    }
}

/// The helper's loop: run each posted job, spin [`UpdateThreads::SPIN`] for the next, then
/// park until a poster unparks it.
fn helper(s: &Shared) {
    loop {
        let mut since = Instant::now();
        let mut n = 0u32;
        loop {
            match s.state.load(SeqCst) {
                POSTED
                    if s.state
                        .compare_exchange(POSTED, RUNNING, SeqCst, SeqCst)
                        .is_ok() =>
                {
                    break;
                }
                EXIT => return,
                _ => {}
            }
            n = n.wrapping_add(1);
            if !n.is_multiple_of(64) {
                std::hint::spin_loop();
                continue;
            }
            if since.elapsed() < UpdateThreads::SPIN {
                // The caller may be waiting for this core (both threads on one).
                thread::yield_now();
                continue;
            }
            s.sleeping.store(true, SeqCst);
            // A job posted after this check unparks the helper (it reads `sleeping` after
            // posting), and an unpark before `park` makes `park` return at once.
            if s.state.load(SeqCst) != POSTED {
                thread::park();
            }
            s.sleeping.store(false, SeqCst);
            since = Instant::now();
        }
        // SAFETY: RUNNING: the poster wrote the job before posting it and waits for DONE.
        if let Some(job) = unsafe { (*s.job.get()).take() } {
            // SAFETY: the closure lives until the poster sees DONE.
            unsafe { (*job)() };
        }
        s.state.store(DONE, SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_closures_run_and_the_second_on_the_helper_while_the_first_runs() {
        let t = UpdateThreads::new("test-helper", || {}).expect("helper");
        let here = thread::current().id();
        for i in 0..200u64 {
            let started = AtomicBool::new(false);
            // The first waits for the second to start, so the helper takes it (a caller done
            // first runs a job the helper has not taken itself).
            let first = || {
                let start = Instant::now();
                while !started.load(SeqCst) && start.elapsed() < Duration::from_secs(5) {
                    std::hint::spin_loop();
                }
                i * 2
            };
            let second = || {
                started.store(true, SeqCst);
                (i * 3, thread::current().id())
            };
            let (a, (b, id)) = t.join(first, second);
            assert_eq!((a, b), (i * 2, i * 3));
            assert_ne!(id, here);
        }
    }

    #[test]
    fn a_caller_done_first_may_run_the_second_itself_and_the_results_are_the_same() {
        let t = UpdateThreads::new("test-helper", || {}).expect("helper");
        for i in 0..10_000u64 {
            assert_eq!(t.join(|| i, || i + 1), (i, i + 1));
        }
    }

    #[test]
    fn a_parked_helper_is_woken_for_the_next_job() {
        let t = UpdateThreads::new("test-helper", || {}).expect("helper");
        for _ in 0..5 {
            thread::sleep(UpdateThreads::SPIN * 10);
            let (_, b) = t.join(|| (), || 7);
            assert_eq!(b, 7);
        }
    }

    #[test]
    fn a_join_inside_a_join_runs_in_turn() {
        let t = UpdateThreads::new("test-helper", || {}).expect("helper");
        let (a, b) = t.join(|| t.join(|| 1, || 2), || 3);
        assert_eq!((a, b), ((1, 2), 3));
    }

    #[test]
    fn a_panic_on_the_helper_reaches_the_caller_and_the_threads_go_on() {
        let t = UpdateThreads::new("test-helper", || {}).expect("helper");
        let r = catch_unwind(AssertUnwindSafe(|| {
            t.join(|| 1, || -> i32 { panic!("boom") })
        }));
        assert!(r.is_err());
        let r = catch_unwind(AssertUnwindSafe(|| {
            t.join(|| -> i32 { panic!("here") }, || 2)
        }));
        assert!(r.is_err());
        assert_eq!(t.join(|| 1, || 2), (1, 2));
    }

    #[test]
    fn borrowed_data_is_written_by_both_sides() {
        let t = UpdateThreads::new("test-helper", || {}).expect("helper");
        let mut left = vec![0u32; 1000];
        let mut right = vec![0u32; 1000];
        t.join(
            || left.iter_mut().for_each(|v| *v += 1),
            || right.iter_mut().for_each(|v| *v += 2),
        );
        assert!(left.iter().all(|&v| v == 1) && right.iter().all(|&v| v == 2));
    }
}
