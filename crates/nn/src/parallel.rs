//! A two-part work split that a second thread may join: the update's products on both cores
//! without changing a single trained byte.
//!
//! Why: with the pipelined collector the environment thread finishes its four steps in about
//! half the time the learner needs for one update, then idles. The update is made of phases whose
//! work splits into independent parts with *fixed* boundaries: a matrix product by rows of its
//! output (each element stays the same dot product, in the same order, by the same kernel), and
//! elementwise passes (bias + ReLU, the ReLU mask, Adam, Polyak) by index ranges. Reductions
//! across a boundary (the global-norm clip's f64 sum, the loss sums) stay whole on the leader.
//! So whoever runs a part, the bytes are the same; only the wall time depends on who helps.
//!
//! Protocol: the leader (the learner's thread, inside [`Crew::lead`]) publishes each phase as two
//! parts and claims them one at a time; a helper (inside [`Crew::help`], e.g. the collector once
//! its round's steps are done) claims whatever part is still open. A claim is one
//! compare-and-swap on a word holding (phase number, parts claimed), so each part runs exactly
//! once; the leader returns from a phase only after the parts a helper claimed are finished.
//! Without a crew (any thread outside `lead`, every test by default) [`split`] runs part 0, then
//! part 1, on the calling thread: the same code, the same order.

use std::cell::{Cell, UnsafeCell};
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, Ordering};

/// Parts per phase.
const PARTS: u64 = 2;
/// Low bits of [`Crew::state`]: parts claimed in the current phase; the rest: the phase number.
const CLAIM_BITS: u32 = 8;
const CLAIM_MASK: u64 = (1 << CLAIM_BITS) - 1;

/// The phase a leader publishes: part `i` is `job(i)`.
type Job<'a> = &'a (dyn Fn(usize) + Sync);

/// The shared board between one leader and any number of helpers.
#[derive(Debug)]
pub struct Crew {
    /// `(phase << CLAIM_BITS) | parts claimed`; only the leader starts a phase.
    state: AtomicU64,
    /// Points at the current phase's [`Job`] (on the leader's stack), valid while a part of it
    /// is claimable or running.
    job: AtomicPtr<()>,
    /// Parts finished by helpers, ever.
    helped: AtomicU64,
    /// Leader only: the value of `helped` the leader has accounted for.
    helped_seen: AtomicU64,
    /// Set by [`Crew::release`]: helpers return.
    released: AtomicBool,
    /// A helper's part panicked (the leader re-raises it).
    helper_panicked: AtomicBool,
    /// A leader is inside [`Crew::lead`] (one at a time).
    led: AtomicBool,
}

thread_local! {
    /// The crew this thread leads, if any (set by [`Crew::lead`]).
    static LED: Cell<*const Crew> = const { Cell::new(std::ptr::null()) };
}

impl Default for Crew {
    fn default() -> Self {
        Self::new()
    }
}

/// Spin a little, then yield, then sleep: most waits are short (a part of a small network's
/// update) but must not starve a thread that shares the core, and a long one (a pixel
/// encoder's part) should not burn a core in `sched_yield` calls.
#[derive(Debug, Default)]
pub struct Backoff {
    spins: u32,
    yielding_since: Option<std::time::Instant>,
}

/// Spins before [`Backoff`] yields.
const SPINS: u32 = 128;
/// How long [`Backoff`] yields before it sleeps (longer than the state network's waits, so
/// their timing is as before), and how long each sleep is.
const YIELD_FOR: std::time::Duration = std::time::Duration::from_millis(2);
const SLEEP: std::time::Duration = std::time::Duration::from_micros(50);

impl Backoff {
    /// Waits until `ready()` (spinning, then yielding, then sleeping).
    pub fn until(ready: impl Fn() -> bool) {
        let mut backoff = Self::default();
        while !ready() {
            backoff.wait();
        }
    }

    fn wait(&mut self) {
        if self.spins < SPINS {
            self.spins += 1;
            std::hint::spin_loop();
            return;
        }
        let since = *self.yielding_since.get_or_insert_with(std::time::Instant::now);
        if since.elapsed() < YIELD_FOR {
            std::thread::yield_now();
        } else {
            std::thread::sleep(SLEEP);
        }
    }
}

/// Each part's data, taken exactly once by whoever claimed its index.
struct Slot<T>(UnsafeCell<Option<T>>);

// SAFETY: a slot is only touched by the one thread that claimed its index (the claim protocol
// hands every index out exactly once), so sharing the array across threads moves each `T` to at
// most one other thread: `T: Send` suffices.
unsafe impl<T: Send> Sync for Slot<T> {}

impl Crew {
    /// A crew with no phase open.
    pub fn new() -> Self {
        Self {
            state: AtomicU64::new(PARTS), // phase 0, all parts claimed: nothing to take
            job: AtomicPtr::new(std::ptr::null_mut()),
            helped: AtomicU64::new(0),
            helped_seen: AtomicU64::new(0),
            released: AtomicBool::new(false),
            helper_panicked: AtomicBool::new(false),
            led: AtomicBool::new(false),
        }
    }

    /// Runs `f` on this thread as the crew's leader: every [`split`] inside it publishes its
    /// parts to the crew. Panics if another thread leads the crew now, or if this thread already
    /// leads one.
    pub fn lead<R>(&self, f: impl FnOnce() -> R) -> R {
        assert!(!self.led.swap(true, Ordering::AcqRel), "a crew has one leader at a time");
        struct Unset<'a>(&'a AtomicBool);
        impl Drop for Unset<'_> {
            fn drop(&mut self) {
                LED.with(|c| c.set(std::ptr::null()));
                self.0.store(false, Ordering::Release);
            }
        }
        LED.with(|c| {
            assert!(c.get().is_null(), "this thread already leads a crew");
            c.set(self);
        });
        let _unset = Unset(&self.led);
        f()
    }

    /// Takes open parts of the leader's phases until [`Crew::release`]; returns then (after the
    /// part it is running, if any). A panicking part is reported to the leader, and this helper
    /// stops helping.
    pub fn help(&self) {
        self.help_until(|| false);
    }

    /// [`Crew::help`] until `stop()` is true (checked between parts) or [`Crew::release`].
    pub fn help_until(&self, stop: impl Fn() -> bool) {
        let mut backoff = Backoff::default();
        loop {
            // Checked first: a helper that is due elsewhere (the collector's next round) leaves
            // the leader's next phase to the leader.
            if stop() || self.released.load(Ordering::Acquire) {
                return;
            }
            let s = self.state.load(Ordering::Acquire);
            let claimed = s & CLAIM_MASK;
            if claimed < PARTS
                && self.state.compare_exchange(s, s + 1, Ordering::AcqRel, Ordering::Relaxed).is_ok()
            {
                // SAFETY: the claim succeeded on the phase the leader published together with
                // `job` (stored before the phase's Release store, read after our Acquire CAS on
                // it or a later RMW of its release sequence), and the leader does not leave the
                // phase, so the `Job` stays alive, until this part is counted in `helped`.
                let job = unsafe { *self.job.load(Ordering::Relaxed).cast::<Job<'_>>() };
                let ran = catch_unwind(AssertUnwindSafe(|| job(claimed as usize)));
                if ran.is_err() {
                    self.helper_panicked.store(true, Ordering::Release);
                }
                self.helped.fetch_add(1, Ordering::Release);
                if ran.is_err() {
                    return;
                }
                backoff = Backoff::default();
                continue;
            }
            backoff.wait();
        }
    }

    /// Parts helpers have finished so far (how much help there was; never part of a result).
    pub fn parts_helped(&self) -> u64 {
        self.helped.load(Ordering::Acquire)
    }

    /// Ends [`Crew::help`] on every helper (the leader's phases then run on the leader alone).
    pub fn release(&self) {
        self.released.store(true, Ordering::Release);
    }

    /// [`Crew::release`] when the guard drops, so a panic on the leader cannot leave helpers
    /// (and a scope joining them) waiting forever.
    pub fn release_on_drop(&self) -> SetOnDrop<'_> {
        SetOnDrop(&self.released)
    }

    /// One phase: `work(part)` for both parts, some perhaps on a helper; returns when both are
    /// done. Leader only.
    fn run<T: Send>(&self, parts: [T; 2], work: &(dyn Fn(T) + Sync)) {
        let slots = parts.map(|p| Slot(UnsafeCell::new(Some(p))));
        let job = |i: usize| {
            // SAFETY: index `i` was claimed exactly once (see `Slot`), by the thread running this.
            let part = unsafe { (*slots[i].0.get()).take() };
            work(part.expect("each part is claimed once"));
        };
        let job: Job<'_> = &job;
        self.job.store((&raw const job).cast_mut().cast(), Ordering::Relaxed);
        let phase = (self.state.load(Ordering::Relaxed) >> CLAIM_BITS) + 1;
        self.state.store(phase << CLAIM_BITS, Ordering::Release);
        let mut own = 0;
        let mut failure = None;
        loop {
            let s = self.state.load(Ordering::Relaxed);
            let claimed = s & CLAIM_MASK;
            if claimed >= PARTS {
                break;
            }
            if self.state.compare_exchange_weak(s, s + 1, Ordering::AcqRel, Ordering::Relaxed).is_ok() {
                own += 1;
                // A panic here must still wait for the helper's part, which borrows `slots`.
                if let Err(panic) = catch_unwind(AssertUnwindSafe(|| job(claimed as usize))) {
                    failure.get_or_insert(panic);
                }
            }
        }
        let expected = self.helped_seen.load(Ordering::Relaxed) + (PARTS - own);
        let mut backoff = Backoff::default();
        while self.helped.load(Ordering::Acquire) < expected {
            backoff.wait();
        }
        self.helped_seen.store(expected, Ordering::Relaxed);
        // Cleared as it is reported, so the crew can be led again after the panic is handled.
        let helper_failed = self.helper_panicked.swap(false, Ordering::AcqRel);
        if let Some(panic) = failure {
            resume_unwind(panic);
        }
        assert!(!helper_failed, "a crew helper's part panicked");
    }
}

/// Sets its flag when dropped (the end of a helping period, also on unwind).
#[derive(Debug)]
pub struct SetOnDrop<'a>(pub &'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// Runs `work` on both parts: published to the crew this thread leads (so a helper may take
/// one), or, outside [`Crew::lead`], part 0 then part 1 right here. Parts must be independent:
/// the result may not depend on which thread ran which, or in which order.
pub fn split<T: Send>(parts: [T; 2], work: impl Fn(T) + Sync) {
    let crew = LED.with(Cell::get);
    if crew.is_null() {
        for p in parts {
            work(p);
        }
        return;
    }
    // SAFETY: `LED` is non-null only inside `Crew::lead`, which borrows the crew for as long.
    unsafe { &*crew }.run(parts, &work);
}

/// Where a split of `n` rows (or elements) falls: half, rounded up to a multiple of 8 (so the
/// edge falls on a tile edge of matrixmultiply's 8- and 16-row kernels: fewer partial tiles;
/// the values do not depend on it), at most `n`. A function of `n` only.
pub fn split_point(n: usize) -> usize {
    n.div_ceil(2).next_multiple_of(8).min(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn without_a_crew_parts_run_in_order_here() {
        let seen = std::sync::Mutex::new(Vec::new());
        split([1, 2], |p| seen.lock().unwrap().push((p, std::thread::current().id())));
        let me = std::thread::current().id();
        assert_eq!(*seen.lock().unwrap(), vec![(1, me), (2, me)]);
    }

    #[test]
    fn every_part_runs_once_with_helpers() {
        // Many phases, two helpers racing the leader: each part exactly once, all done on return.
        let crew = Crew::new();
        let helper_parts = AtomicUsize::new(0);
        std::thread::scope(|s| {
            for _ in 0..2 {
                s.spawn(|| crew.help());
            }
            crew.lead(|| {
                let mut out = vec![0u32; 64];
                for round in 0..2000u32 {
                    let (lo, hi) = out.split_at_mut(split_point(64));
                    let leader = std::thread::current().id();
                    split([lo, hi], |part| {
                        if std::thread::current().id() != leader {
                            helper_parts.fetch_add(1, Ordering::Relaxed);
                        }
                        for x in part.iter_mut() {
                            *x += 1;
                        }
                    });
                    assert!(out.iter().all(|&x| x == round + 1), "phase {round} complete on return");
                }
            });
            crew.release();
        });
        // Not asserted to be > 0 (scheduling), but reported when the test runs with --nocapture.
        eprintln!("helpers ran {} of 4000 parts", helper_parts.load(Ordering::Relaxed));
    }

    #[test]
    fn a_panicking_part_reaches_the_leader() {
        let crew = Crew::new();
        let result = std::thread::scope(|s| {
            s.spawn(|| crew.help());
            let r = catch_unwind(AssertUnwindSafe(|| {
                crew.lead(|| split([0, 1], |p| assert!(p == 0 && p == 1, "part {p} fails")))
            }));
            crew.release();
            r
        });
        assert!(result.is_err());
        // The crew can be led again afterwards.
        crew.lead(|| split([1, 2], |_| {}));
    }

    #[test]
    fn split_points_are_whole_tiles() {
        assert_eq!(split_point(256), 128);
        assert_eq!(split_point(9), 8);
        assert_eq!(split_point(50), 32);
        assert_eq!(split_point(4), 4);
        assert_eq!(split_point(0), 0);
    }
}
