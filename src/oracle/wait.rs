//! CPU slots, and waiting without one: how an oracle that waits on the world outside
//! this process (a server's reply) lets another episode compute meanwhile.
//!
//! A thread computes holding one of a scheduler's `n` [`CpuSlots`]
//! ([`CpuSlots::run`]); [`waiting`] gives the slot back for the length of a wait and takes
//! one again before the thread goes on. The episode scheduler (`crate::run::sched`) runs
//! episodes in slots; the live HTTP VLM waits in [`waiting`]. Outside a slot (a test, a
//! single call) `waiting` just runs its closure. Timing only: nothing here changes what
//! any call computes.

use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};

/// Set when the process is asked to stop (SIGINT, SIGTERM; `main.rs` sets it): a live
/// oracle waiting on a server gives up its request ([`crate::oracle::vlm::VlmError::Stopped`])
/// instead of holding the run, and episode sets start no new episode.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// Whether a stop was asked for.
pub fn stopping() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// Sleeps for `d`, or less when a stop is asked for meanwhile (checked every 50 ms);
/// whether it slept the whole time.
#[allow(clippy::disallowed_methods, reason = "a backoff's sleep: when a retry happens, not what it answers")]
pub fn sleep_unless_stopped(d: std::time::Duration) -> bool {
    let end = std::time::Instant::now() + d;
    loop {
        if stopping() {
            return false;
        }
        let now = std::time::Instant::now();
        if now >= end {
            return true;
        }
        std::thread::sleep((end - now).min(std::time::Duration::from_millis(50)));
    }
}

/// `n` CPU slots: at most `n` threads compute inside [`CpuSlots::run`] at once.
#[derive(Debug)]
pub struct CpuSlots {
    free: Mutex<usize>,
    freed: Condvar,
}

thread_local! {
    /// The slots this thread holds one of, while it holds one.
    static HELD: RefCell<Option<Arc<CpuSlots>>> = const { RefCell::new(None) };
}

impl CpuSlots {
    pub fn new(n: usize) -> Arc<Self> {
        Arc::new(CpuSlots { free: Mutex::new(n.max(1)), freed: Condvar::new() })
    }

    fn take(&self) {
        let mut free = self.free.lock().unwrap_or_else(|p| p.into_inner());
        while *free == 0 {
            free = self.freed.wait(free).unwrap_or_else(|p| p.into_inner());
        }
        *free -= 1;
    }

    fn give(&self) {
        *self.free.lock().unwrap_or_else(|p| p.into_inner()) += 1;
        self.freed.notify_one();
    }

    /// Runs `f` on this thread holding one slot, waiting for one first; the slot is given
    /// back when `f` returns (or unwinds). Inside, [`waiting`] lends it out. Not nested:
    /// a job holds one slot.
    pub fn run<T>(self: &Arc<Self>, f: impl FnOnce() -> T) -> T {
        debug_assert!(!holds_slot(), "CpuSlots::run is not nested");
        self.take();
        HELD.with(|h| *h.borrow_mut() = Some(Arc::clone(self)));
        struct Release;
        impl Drop for Release {
            fn drop(&mut self) {
                // `waiting` always takes a slot back (even unwinding), so this thread
                // holds the one to give back here.
                if let Some(s) = HELD.with(|h| h.borrow_mut().take()) {
                    s.give();
                }
            }
        }
        let _release = Release;
        f()
    }
}

/// Runs `f`, a wait on something outside this process, without holding this thread's CPU
/// slot (if it holds one: outside a scheduled episode this is just `f()`), and takes a
/// slot again before returning, so what follows computes under the limit again.
pub fn waiting<T>(f: impl FnOnce() -> T) -> T {
    let Some(slots) = HELD.with(|h| h.borrow_mut().take()) else { return f() };
    slots.give();
    struct Retake(Arc<CpuSlots>);
    impl Drop for Retake {
        fn drop(&mut self) {
            self.0.take();
            let s = Arc::clone(&self.0);
            HELD.with(|h| *h.borrow_mut() = Some(s));
        }
    }
    let _retake = Retake(slots);
    f()
}

/// Whether this thread holds a CPU slot now (for tests and assertions).
pub fn holds_slot() -> bool {
    HELD.with(|h| h.borrow().is_some())
}
