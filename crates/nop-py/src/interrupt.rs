//! Long work off the interpreter: the GIL released, Ctrl-C honoured within a
//! tick, and a panic in the work turned into a `nop.NopError` (never a
//! `PanicException` or a `KeyboardInterrupt` that nobody pressed).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use pyo3::prelude::*;

use crate::errors::{to_py, IntoPyResult};

/// How often the interpreter is asked about Ctrl-C (and `tick` is called).
pub const TICK: Duration = Duration::from_millis(20);

/// The message of a panic payload.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Run `work` on a scoped thread while this one, every [`TICK`], checks for
/// Ctrl-C and calls `tick` (progress). Ctrl-C or an error from `tick` sets
/// `cancel`, which `work` must poll; the Python error is returned once the
/// work has stopped.
pub fn run<T: Send>(
    py: Python<'_>,
    cancel: &AtomicBool,
    mut tick: impl FnMut(Python<'_>) -> PyResult<()> + Send,
    work: impl FnOnce() -> nop_core::Result<T> + Send,
) -> PyResult<T> {
    let mut python_error: Option<PyErr> = None;
    let result = py.detach(|| {
        std::thread::scope(|scope| {
            let worker = scope.spawn(work);
            while !worker.is_finished() {
                std::thread::sleep(TICK);
                if python_error.is_some() {
                    continue;
                }
                Python::attach(|py| {
                    if let Err(e) = py.check_signals().and_then(|_| tick(py)) {
                        cancel.store(true, Ordering::Relaxed);
                        python_error = Some(e);
                    }
                });
            }
            worker.join().unwrap_or_else(|payload| Err(nop_core::NopError::Internal { message: panic_message(payload.as_ref()) }))
        })
    });
    if let Some(e) = python_error {
        return Err(e);
    }
    result.py(py)
}

/// Parallel work with progress: `work(cancel, done)` runs inside a pool of
/// `threads` workers (`None`: one per core) off the interpreter, counting the
/// items it has finished in `done`; `progress(done, total)` is called about
/// every 50 ms and once at the end, Ctrl-C is honoured as in [`run`].
pub fn run_parallel<T: Send>(
    py: Python<'_>,
    threads: Option<usize>,
    total: usize,
    progress: Option<Bound<'_, PyAny>>,
    work: impl FnOnce(&AtomicBool, &AtomicUsize) -> nop_core::Result<T> + Send,
) -> PyResult<T> {
    if let Some(t) = threads {
        nop_core::limits::check_threads("threads", t).py(py)?;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| to_py(py, nop_core::NopError::Internal { message: format!("cannot start the thread pool: {e}") }))?;
    let (cancel, done) = (AtomicBool::new(false), AtomicUsize::new(0));
    let progress = progress.map(|p| p.unbind());
    let mut last = Instant::now();
    let tick = |py: Python<'_>| -> PyResult<()> {
        // Progress about every 50 ms; Ctrl-C every tick.
        if last.elapsed() < Duration::from_millis(50) {
            return Ok(());
        }
        last = Instant::now();
        match &progress {
            Some(cb) => cb.call1(py, (done.load(Ordering::Relaxed), total)).map(|_| ()),
            None => Ok(()),
        }
    };
    let out = run(py, &cancel, tick, || pool.install(|| work(&cancel, &done)))?;
    if let Some(cb) = &progress {
        cb.call1(py, (total, total))?;
    }
    Ok(out)
}

/// A probe for the tests: a panic inside a rayon worker surfaces as `nop.NopError`.
#[pyfunction]
pub fn _panic_in_worker(py: Python<'_>) -> PyResult<()> {
    use rayon::prelude::*;
    let cancel = AtomicBool::new(false);
    run(
        py,
        &cancel,
        |_| Ok(()),
        || {
            (0..64).into_par_iter().for_each(|i| {
                if i == 17 {
                    panic!("probe panic in worker {i}");
                }
            });
            Ok(())
        },
    )
}
