//! A team of persistent worker threads for calls that split a fixed amount
//! of work into items (the vector env's step: one item per group of four
//! arms), thousands of times a second, ~100 µs each.
//!
//! [`Team::run_items`] runs `f(i)` for every item once, on the calling thread
//! and the workers: each takes its own contiguous run of the items first (the
//! same run every call, so their data stays in that core's cache), then
//! helps with the runs of threads that are late. The call returns when every
//! item is done; it waits only for workers that joined it, so a worker that
//! is descheduled (more threads than cores, other work on them) or still
//! waking delays it by at most the item it holds. Between calls a worker
//! waits spinning (yielding its core to any other runnable thread) for
//! [`SPIN`], then parked on a condition variable.
//!
//! Why not rayon's pool: `install` hands the call to a sleeping worker and
//! blocks the caller, so one call costs up to three thread wake-ups. On a
//! 2-vCPU VM that was ~30 µs per call (64 arms: 146 µs on 2 threads against
//! 226 µs on one, where 113 is perfect). Here the caller works too, and a
//! worker that is still spinning joins within a cache-line transfer.
//! Nothing is allocated per call.

use std::cell::UnsafeCell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a worker spins for the next call before it parks: a step loop
/// whose policy answers within this keeps its workers awake, a slower one
/// costs one wake-up per call (while the caller works).
pub const SPIN: Duration = Duration::from_micros(200);

/// In [`Inner::joined`]: the current call takes no more workers.
const CLOSED: usize = 1 << (usize::BITS - 1);

/// The job of the current call: `f` with its lifetime erased (see [`run_on`]).
#[derive(Clone, Copy)]
struct Job(*const (dyn Fn(usize) + Sync + 'static));

// SAFETY: the pointer is to a `Sync` closure, only called while `run_on` keeps it alive.
unsafe impl Send for Job {}

struct Inner {
    /// Bumped once per call (and once to stop): it wakes the workers for the current job.
    generation: AtomicU64,
    /// Written by the caller while the call is closed, read by workers that joined it.
    job: UnsafeCell<Option<Job>>,
    /// Workers inside the current job, plus [`CLOSED`] once the caller has finished its part.
    joined: AtomicUsize,
    panicked: AtomicBool,
    stop: AtomicBool,
    /// Workers parked (or about to park) on `wake`.
    sleepers: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
}

// SAFETY: `job` is written only by `run_on` (which `&mut Team` makes exclusive) while the call
// is closed and no worker is inside (`joined == CLOSED`); a worker reads it only after joining
// an open call (acquire on `joined`, which the caller opened with release after the write).
unsafe impl Sync for Inner {}

/// `workers` threads plus the caller; see the [module doc](self).
pub struct Team {
    inner: Arc<Inner>,
    handles: Vec<JoinHandle<()>>,
    /// The next unclaimed item of each thread's run (one cache line each).
    claims: Vec<Claim>,
}

#[repr(align(64))]
struct Claim(AtomicUsize);

impl std::fmt::Debug for Team {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Team").field("threads", &self.threads()).finish()
    }
}

impl Team {
    /// A team of `threads` (≥ 1): the caller and `threads − 1` workers.
    pub fn new(threads: usize) -> std::io::Result<Team> {
        let inner = Arc::new(Inner {
            generation: AtomicU64::new(0),
            job: UnsafeCell::new(None),
            joined: AtomicUsize::new(CLOSED),
            panicked: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
        });
        let claims = (0..threads.max(1)).map(|_| Claim(AtomicUsize::new(0))).collect();
        let mut team = Team { inner, handles: Vec::with_capacity(threads.saturating_sub(1)), claims };
        for share in 1..threads.max(1) {
            let inner = team.inner.clone();
            // On an error the team built so far is dropped, which stops its workers.
            let handle = std::thread::Builder::new().name(format!("nop-team-{share}")).spawn(move || work(&inner, share))?;
            team.handles.push(handle);
        }
        Ok(team)
    }

    /// Threads per call: the caller and the workers.
    pub fn threads(&self) -> usize {
        self.handles.len() + 1
    }

    /// `f(i)` for every item i in 0..items, each exactly once per call (the
    /// claim is an atomic counter); see the [module doc](self). A panic in
    /// an item is re-raised here once every thread has left the call (the
    /// items after it in that thread may not have run).
    pub fn run_items<F: Fn(usize) + Sync>(&mut self, items: usize, f: F) {
        let threads = self.claims.len();
        let per = items.div_ceil(threads);
        for (s, claim) in self.claims.iter().enumerate() {
            // Published to the workers by the opening of the call in `run_on`.
            claim.0.store((s * per).min(items), Ordering::Relaxed);
        }
        let claims = &self.claims;
        let job = |s: usize| {
            for owner in (0..threads).map(|k| (s + k) % threads) {
                let end = ((owner + 1) * per).min(items);
                loop {
                    let i = claims[owner].0.fetch_add(1, Ordering::Relaxed);
                    if i >= end {
                        break;
                    }
                    f(i);
                }
            }
        };
        run_on(&self.inner, self.handles.len(), &job);
    }
}

/// One call: `f(0)` here and `f(s)` in every worker s that joins before this
/// thread is done with `f(0)`; returns when all that joined have finished.
/// (`f` must be complete with any subset of the workers: `run_items` is.)
fn run_on(inner: &Inner, workers: usize, f: &(dyn Fn(usize) + Sync)) {
    if workers == 0 {
        return f(0);
    }
    // SAFETY: only the lifetime is erased. A worker calls the job only after joining the
    // open call, and `Wait` below does not return (nor unwind past) before the call is
    // closed and every worker that joined has left, so `f` outlives every use.
    let job: *const (dyn Fn(usize) + Sync + 'static) = unsafe { std::mem::transmute(f) };
    // SAFETY: exclusive (the caller holds `&mut Team`) and closed with no worker inside.
    unsafe { *inner.job.get() = Some(Job(job)) };
    // Open (keeping the count of any stale worker still leaving the last call).
    inner.joined.fetch_and(!CLOSED, Ordering::Release);
    inner.generation.fetch_add(1, Ordering::SeqCst);
    if inner.sleepers.load(Ordering::SeqCst) > 0 {
        let _guard = inner.lock.lock().unwrap_or_else(|e| e.into_inner());
        inner.wake.notify_all();
    }
    let wait = Wait(inner);
    let mine = catch_unwind(AssertUnwindSafe(|| f(0)));
    drop(wait);
    let theirs = inner.panicked.swap(false, Ordering::Relaxed);
    if let Err(payload) = mine {
        std::panic::resume_unwind(payload);
    }
    assert!(!theirs, "a worker of the team panicked (its message is printed above)");
}

impl Drop for Team {
    fn drop(&mut self) {
        self.inner.stop.store(true, Ordering::SeqCst);
        self.inner.generation.fetch_add(1, Ordering::SeqCst);
        {
            let _guard = self.inner.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.inner.wake.notify_all();
        }
        for handle in self.handles.drain(..) {
            let _ = handle.join();
        }
    }
}

/// Closes the call and waits (on drop, so also while unwinding) until every
/// worker that joined it has left.
struct Wait<'a>(&'a Inner);

impl Drop for Wait<'_> {
    fn drop(&mut self) {
        self.0.joined.fetch_or(CLOSED, Ordering::AcqRel);
        let mut spins = 0u32;
        while self.0.joined.load(Ordering::Acquire) != CLOSED {
            spins = spins.saturating_add(1);
            if spins < 256 {
                std::hint::spin_loop();
            } else {
                // A worker descheduled inside its item: let it run.
                std::thread::yield_now();
            }
        }
    }
}

/// A worker: the job of each new generation, if its call is still open, until stopped.
fn work(inner: &Inner, share: usize) {
    let mut seen = 0u64;
    loop {
        seen = next_generation(inner, seen);
        if inner.stop.load(Ordering::SeqCst) {
            return;
        }
        if inner.joined.fetch_add(1, Ordering::AcqRel) & CLOSED == 0 {
            // SAFETY: joined an open call: its job is published (acquire above) and stays
            // alive until this worker leaves (`Wait`).
            let job = unsafe { *inner.job.get() }.expect("an open call has a job");
            let f = unsafe { &*job.0 };
            if catch_unwind(AssertUnwindSafe(|| f(share))).is_err() {
                inner.panicked.store(true, Ordering::Relaxed);
            }
        }
        inner.joined.fetch_sub(1, Ordering::Release);
    }
}

/// The first generation after `seen`: spinning for [`SPIN`], then parked. The spin yields the
/// core after a few rounds: with more threads than cores (or other work on them), a waiting
/// worker must not hold a core that another thread needs.
fn next_generation(inner: &Inner, seen: u64) -> u64 {
    let start = Instant::now();
    let mut spins = 0u32;
    loop {
        let g = inner.generation.load(Ordering::Acquire);
        if g != seen {
            return g;
        }
        spins = spins.wrapping_add(1);
        if spins < 64 {
            std::hint::spin_loop();
        } else {
            std::thread::yield_now();
            if spins.is_multiple_of(16) && start.elapsed() > SPIN {
                break;
            }
        }
    }
    let mut guard = inner.lock.lock().unwrap_or_else(|e| e.into_inner());
    // SeqCst pairs with the caller's bump-then-check: either it sees this sleeper and
    // notifies under the lock, or this load sees its bump (no lost wake-up).
    inner.sleepers.fetch_add(1, Ordering::SeqCst);
    loop {
        let g = inner.generation.load(Ordering::SeqCst);
        if g != seen {
            inner.sleepers.fetch_sub(1, Ordering::SeqCst);
            return g;
        }
        guard = inner.wake.wait(guard).unwrap_or_else(|e| e.into_inner());
    }
}

/// A slice whose disjoint ranges the items of one [`Team::run_items`] call
/// take: `&mut` access from a `Fn` shared by all threads.
pub struct Shares<'a, T> {
    ptr: *mut T,
    len: usize,
    _slice: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: it hands out `&mut` to disjoint ranges only (the caller of `range` promises it),
// so sharing it across threads is sharing `&mut [T]` pieces: needs `T: Send`.
unsafe impl<T: Send> Sync for Shares<'_, T> {}

impl<'a, T> Shares<'a, T> {
    /// The slice to share out.
    pub fn new(slice: &'a mut [T]) -> Self {
        Shares { ptr: slice.as_mut_ptr(), len: slice.len(), _slice: std::marker::PhantomData }
    }

    /// Elements `start..end` (clipped to the length).
    ///
    /// # Safety
    /// While the result lives, no other call may hold an overlapping range.
    #[allow(clippy::mut_from_ref)] // the point of the type: disjoint `&mut` ranges from a shared view
    pub unsafe fn range(&self, start: usize, end: usize) -> &mut [T] {
        let end = end.min(self.len);
        let start = start.min(end);
        // SAFETY: in bounds (clipped), and the caller promises no overlap.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(start), end - start) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn every_item_runs_once_and_the_caller_takes_over_a_late_share() {
        for (threads, items) in [(1, 7), (2, 16), (3, 10), (4, 3), (2, 0), (5, 64)] {
            let mut team = Team::new(threads).unwrap();
            assert_eq!(team.threads(), threads);
            let counts: Vec<AtomicUsize> = (0..items).map(|_| AtomicUsize::new(0)).collect();
            for _ in 0..500 {
                team.run_items(items, |i| {
                    counts[i].fetch_add(1, Ordering::Relaxed);
                });
            }
            assert!(counts.iter().all(|c| c.load(Ordering::Relaxed) == 500), "{threads} threads, {items} items");
        }
        // The worker holds the first item it gets for 100 ms: the caller does the rest of its
        // run (all but that item; all 16 if the worker came too late for any).
        let mut team = Team::new(2).unwrap();
        let caller = std::thread::current().id();
        let (by_caller, by_worker) = (AtomicUsize::new(0), AtomicUsize::new(0));
        team.run_items(16, |_| {
            if std::thread::current().id() == caller {
                by_caller.fetch_add(1, Ordering::Relaxed);
            } else {
                by_worker.fetch_add(1, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(100));
            }
        });
        let (mine, theirs) = (by_caller.load(Ordering::Relaxed), by_worker.load(Ordering::Relaxed));
        assert!(mine + theirs == 16 && theirs <= 1, "caller {mine}, worker {theirs}");
    }

    #[test]
    fn parked_workers_wake_for_the_next_call() {
        let mut team = Team::new(2).unwrap();
        let caller = std::thread::current().id();
        for _ in 0..3 {
            // Longer than SPIN: the worker has parked. The caller holds item 0 for 100 ms,
            // so item 1 (the worker's run) is the worker's once it has woken.
            std::thread::sleep(SPIN * 5);
            let on_worker = AtomicBool::new(false);
            team.run_items(2, |i| {
                if i == 0 {
                    std::thread::sleep(Duration::from_millis(100));
                } else {
                    on_worker.store(std::thread::current().id() != caller, Ordering::Relaxed);
                }
            });
            assert!(on_worker.load(Ordering::Relaxed), "the parked worker did not take its item within 100 ms");
        }
    }

    #[test]
    fn disjoint_ranges_write_the_whole_slice() {
        let mut team = Team::new(3).unwrap();
        let mut out = vec![0u64; 1001];
        let shares = Shares::new(&mut out);
        team.run_items(101, |item| {
            for (k, x) in unsafe { shares.range(item * 10, (item + 1) * 10) }.iter_mut().enumerate() {
                *x = (item * 10 + k) as u64;
            }
        });
        assert!(out.iter().enumerate().all(|(i, x)| *x == i as u64));
    }

    #[test]
    fn a_panic_reaches_the_caller_after_the_call_finishes() {
        let mut team = Team::new(2).unwrap();
        let done = AtomicUsize::new(0);
        let result = catch_unwind(AssertUnwindSafe(|| {
            team.run_items(8, |i| {
                if i == 5 {
                    panic!("item 5 fails");
                }
                done.fetch_add(1, Ordering::Relaxed);
            })
        }));
        assert!(result.is_err());
        // The items after a panic in the same thread may not run (the call is aborted).
        assert!(done.load(Ordering::Relaxed) <= 7);
        // The team still works afterwards.
        let ran = AtomicUsize::new(0);
        team.run_items(4, |_| {
            ran.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(ran.load(Ordering::Relaxed), 4);
    }
}
