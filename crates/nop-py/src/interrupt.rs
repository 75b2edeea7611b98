//! Long work off the interpreter: the GIL released, Ctrl-C honoured within a
//! tick, and a panic in the work turned into a `nop.NopError` (never a
//! `PanicException` or a `KeyboardInterrupt` that nobody pressed).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use pyo3::prelude::*;

use crate::errors::IntoPyResult;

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
