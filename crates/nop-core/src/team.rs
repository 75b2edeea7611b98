//! A team of persistent worker threads for calls that split a fixed amount
//! of work into one share per thread: the vector env's step, thousands of
//! times a second, ~100 µs each.
//!
//! [`Team::run`] runs `f(0)` in the calling thread and `f(1)`, …, `f(workers)`
//! in the workers, and returns when every share is done. Between calls a
//! worker waits spinning for [`SPIN`], then parked on a condition variable.
//!
//! Why not rayon's pool: `install` hands the call to a sleeping worker and
//! blocks the caller, so one call costs up to three thread wake-ups. On a
//! 2-vCPU VM that was ~30 µs per call (64 arms: 146 µs on 2 threads against
//! 226 µs on one, where 113 is perfect). Here the caller does a share itself
//! and a worker that is still spinning starts within a cache-line transfer;
//! a parked one is woken at the start of the call, while the caller works.
//! Nothing is allocated per call.

use std::cell::UnsafeCell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a worker spins for the next call before it parks: a step loop
/// whose policy answers within this keeps its workers awake, a slower one
/// costs one wake-up per call (overlapped with the caller's share).
pub const SPIN: Duration = Duration::from_micros(200);

/// The job of the current call: `f` with its lifetime erased (see [`Team::run`]).
#[derive(Clone, Copy)]
struct Job(*const (dyn Fn(usize) + Sync + 'static));

// SAFETY: the pointer is to a `Sync` closure, only called while `Team::run` keeps it alive.
unsafe impl Send for Job {}

struct Inner {
    /// Bumped once per call (and once to stop): a worker runs each generation's job once.
    generation: AtomicU64,
    /// Written by the caller before it bumps `generation`, read by workers after they see it.
    job: UnsafeCell<Option<Job>>,
    /// Workers that have not finished the current call.
    pending: AtomicUsize,
    panicked: AtomicBool,
    stop: AtomicBool,
    /// Workers parked (or about to park) on `wake`.
    sleepers: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
}

// SAFETY: `job` is written only by `Team::run` (which `&mut Team` makes exclusive) while no
// worker reads it: before the generation bump (release) that workers load (acquire), and after
// every worker of the previous call has counted itself out of `pending`.
unsafe impl Sync for Inner {}

/// `workers` threads plus the caller; see the [module doc](self).
pub struct Team {
    inner: Arc<Inner>,
    handles: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Team {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Team").field("threads", &self.threads()).finish()
    }
}

impl Team {
    /// A team of `threads` (≥ 1) shares: the caller and `threads − 1` workers.
    pub fn new(threads: usize) -> std::io::Result<Team> {
        let inner = Arc::new(Inner {
            generation: AtomicU64::new(0),
            job: UnsafeCell::new(None),
            pending: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
        });
        let mut team = Team { inner, handles: Vec::with_capacity(threads.saturating_sub(1)) };
        for share in 1..threads.max(1) {
            let inner = team.inner.clone();
            // On an error the team built so far is dropped, which stops its workers.
            let handle = std::thread::Builder::new().name(format!("nop-team-{share}")).spawn(move || work(&inner, share))?;
            team.handles.push(handle);
        }
        Ok(team)
    }

    /// Shares per call: the caller and the workers.
    pub fn threads(&self) -> usize {
        self.handles.len() + 1
    }

    /// `f(s)` for every share s in 0..threads, share 0 in this thread, each
    /// exactly once; returns when all are done. A panic in any share is
    /// re-raised here after every share has finished.
    pub fn run<F: Fn(usize) + Sync>(&mut self, f: F) {
        let workers = self.handles.len();
        if workers == 0 {
            return f(0);
        }
        let inner = &*self.inner;
        let job: &(dyn Fn(usize) + Sync) = &f;
        // SAFETY: only the lifetime is erased. The workers call the job only within this
        // generation, and `Wait` below does not return (nor unwind past) before every worker
        // has finished with it, so `f` outlives every use.
        let job: *const (dyn Fn(usize) + Sync + 'static) = unsafe { std::mem::transmute(job) };
        // SAFETY: exclusive (`&mut self`), and no worker reads `job` now (see `Inner`).
        unsafe { *inner.job.get() = Some(Job(job)) };
        inner.pending.store(workers, Ordering::Relaxed);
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

/// Waits (on drop, so also while unwinding) until every worker has finished the current call.
struct Wait<'a>(&'a Inner);

impl Drop for Wait<'_> {
    fn drop(&mut self) {
        let mut spins = 0u32;
        while self.0.pending.load(Ordering::Acquire) != 0 {
            spins = spins.saturating_add(1);
            if spins < 4096 {
                std::hint::spin_loop();
            } else {
                // A worker descheduled (more threads than cores): let it run.
                std::thread::yield_now();
            }
        }
    }
}

/// A worker: each new generation's job with its share, until stopped.
fn work(inner: &Inner, share: usize) {
    let mut seen = 0u64;
    loop {
        seen = next_generation(inner, seen);
        if inner.stop.load(Ordering::SeqCst) {
            return;
        }
        // SAFETY: the generation bump this worker loaded (acquire) published the job, and the
        // caller keeps it alive until this worker leaves `pending`.
        let job = unsafe { *inner.job.get() }.expect("a job with every generation");
        let f = unsafe { &*job.0 };
        if catch_unwind(AssertUnwindSafe(|| f(share))).is_err() {
            inner.panicked.store(true, Ordering::Relaxed);
        }
        inner.pending.fetch_sub(1, Ordering::Release);
    }
}

/// The first generation after `seen`: spinning for [`SPIN`], then parked.
fn next_generation(inner: &Inner, seen: u64) -> u64 {
    let start = Instant::now();
    let mut spins = 0u32;
    loop {
        let g = inner.generation.load(Ordering::Acquire);
        if g != seen {
            return g;
        }
        std::hint::spin_loop();
        spins = spins.wrapping_add(1);
        if spins.is_multiple_of(256) && start.elapsed() > SPIN {
            break;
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

/// A slice whose disjoint ranges the shares of one [`Team::run`] take, one
/// each: `&mut` access from a `Fn` shared by all shares.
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
    fn every_share_runs_once_per_call() {
        for threads in [1, 2, 3, 5] {
            let mut team = Team::new(threads).unwrap();
            assert_eq!(team.threads(), threads);
            let counts: Vec<AtomicUsize> = (0..threads).map(|_| AtomicUsize::new(0)).collect();
            for _ in 0..2000 {
                team.run(|s| {
                    counts[s].fetch_add(1, Ordering::Relaxed);
                });
            }
            assert!(counts.iter().all(|c| c.load(Ordering::Relaxed) == 2000));
        }
    }

    #[test]
    fn parked_workers_wake_for_the_next_call() {
        let mut team = Team::new(3).unwrap();
        let mut out = vec![0usize; 3];
        for call in 1..=4 {
            // Longer than SPIN: the workers have parked.
            std::thread::sleep(SPIN * 5);
            let shares = Shares::new(&mut out);
            team.run(|s| unsafe { shares.range(s, s + 1) }[0] += s * call);
        }
        assert_eq!(out, vec![0, 10, 20]);
    }

    #[test]
    fn disjoint_ranges_write_the_whole_slice() {
        let mut team = Team::new(2).unwrap();
        let mut out = vec![0u64; 1001];
        let per = out.len().div_ceil(team.threads());
        let shares = Shares::new(&mut out);
        team.run(|s| {
            for (i, x) in unsafe { shares.range(s * per, (s + 1) * per) }.iter_mut().enumerate() {
                *x = (s * per + i) as u64;
            }
        });
        assert!(out.iter().enumerate().all(|(i, x)| *x == i as u64));
    }

    #[test]
    fn a_worker_panic_reaches_the_caller_after_all_shares_finish() {
        let mut team = Team::new(2).unwrap();
        let done = AtomicUsize::new(0);
        let result = catch_unwind(AssertUnwindSafe(|| {
            team.run(|s| {
                if s == 1 {
                    panic!("share 1 fails");
                }
                std::thread::sleep(Duration::from_millis(5));
                done.fetch_add(1, Ordering::Relaxed);
            })
        }));
        assert!(result.is_err());
        assert_eq!(done.load(Ordering::Relaxed), 1);
        // The team still works afterwards.
        let ran = AtomicUsize::new(0);
        team.run(|_| {
            ran.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(ran.load(Ordering::Relaxed), 2);
    }
}
