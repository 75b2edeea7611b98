//! Status codes, each thread's last error, and the guard around every entry
//! point: argument checks (NULL, length, alignment, text) and `catch_unwind`
//! as the last line, so that nothing unwinds into C.

use std::cell::RefCell;
use std::ffi::{c_char, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use nop_core::NopError;

/// What a call returned: `NOP_STATUS_OK` (0), or the kind of its error: one
/// per kind of nop's `NopError` (as the Python exceptions of `nop.errors`),
/// then the C ABI's own two (a NULL pointer, a handle that is not live). The
/// message is [`nop_last_error_message`], on the calling thread.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NopStatus {
    /// Success.
    Ok = 0,
    /// A robot description that cannot be read or is not a supported tree (`NopError::Urdf`).
    UrdfError = 1,
    /// An array of the wrong length (`NopError::Shape`): the length argument is not the one required.
    ShapeError = 2,
    /// An invalid parameter value (`NopError::Config`): JSON, a predictor name, a path, a guard.
    ConfigError = 3,
    /// A computation that diverged (`NopError::Divergence`).
    DivergenceError = 4,
    /// A file that cannot be read (`NopError::Io`).
    IoError = 5,
    /// The ONNX Runtime library is missing or unusable (`NopError::Runtime`).
    RuntimeError = 6,
    /// A neural operator or its card that cannot be used (`NopError::Model`).
    ModelError = 7,
    /// An input that cannot be used now (`NopError::Input`): a time before the current tick, a non-finite value, a misaligned array.
    InputError = 8,
    /// A bug (a panic caught at the boundary, `NopError::Internal`): please report it with the message.
    InternalError = 9,
    /// Interrupted (`NopError::Interrupted`).
    Interrupted = 10,
    /// A pointer argument that must not be NULL was NULL.
    NullPointer = 11,
    /// A handle that is not a live object of its kind: zero (never filled), freed, or another kind's.
    InvalidHandle = 12,
}

impl NopStatus {
    /// The status of a core error.
    pub fn of(e: &NopError) -> NopStatus {
        match e {
            NopError::Urdf { .. } => NopStatus::UrdfError,
            NopError::Shape { .. } => NopStatus::ShapeError,
            NopError::Config { .. } => NopStatus::ConfigError,
            NopError::Divergence { .. } => NopStatus::DivergenceError,
            NopError::Io { .. } => NopStatus::IoError,
            NopError::Runtime { .. } => NopStatus::RuntimeError,
            NopError::Model { .. } => NopStatus::ModelError,
            NopError::Input { .. } => NopStatus::InputError,
            NopError::Internal { .. } => NopStatus::InternalError,
            NopError::Interrupted => NopStatus::Interrupted,
        }
    }

    const ALL: [NopStatus; 13] = [
        NopStatus::Ok,
        NopStatus::UrdfError,
        NopStatus::ShapeError,
        NopStatus::ConfigError,
        NopStatus::DivergenceError,
        NopStatus::IoError,
        NopStatus::RuntimeError,
        NopStatus::ModelError,
        NopStatus::InputError,
        NopStatus::InternalError,
        NopStatus::Interrupted,
        NopStatus::NullPointer,
        NopStatus::InvalidHandle,
    ];

    /// The enumerator's name in nop.h, NUL-terminated.
    fn name(self) -> &'static CStr {
        match self {
            NopStatus::Ok => c"NOP_STATUS_OK",
            NopStatus::UrdfError => c"NOP_STATUS_URDF_ERROR",
            NopStatus::ShapeError => c"NOP_STATUS_SHAPE_ERROR",
            NopStatus::ConfigError => c"NOP_STATUS_CONFIG_ERROR",
            NopStatus::DivergenceError => c"NOP_STATUS_DIVERGENCE_ERROR",
            NopStatus::IoError => c"NOP_STATUS_IO_ERROR",
            NopStatus::RuntimeError => c"NOP_STATUS_RUNTIME_ERROR",
            NopStatus::ModelError => c"NOP_STATUS_MODEL_ERROR",
            NopStatus::InputError => c"NOP_STATUS_INPUT_ERROR",
            NopStatus::InternalError => c"NOP_STATUS_INTERNAL_ERROR",
            NopStatus::Interrupted => c"NOP_STATUS_INTERRUPTED",
            NopStatus::NullPointer => c"NOP_STATUS_NULL_POINTER",
            NopStatus::InvalidHandle => c"NOP_STATUS_INVALID_HANDLE",
        }
    }
}

/// Why a call failed: a core error, or one of the boundary's own.
#[derive(Debug)]
pub(crate) enum Failure {
    Core(NopError),
    /// The argument that was NULL.
    Null(&'static str),
    /// A handle that is not live, and why.
    Handle(String),
}

impl From<NopError> for Failure {
    fn from(e: NopError) -> Self {
        Failure::Core(e)
    }
}

impl Failure {
    fn status(&self) -> NopStatus {
        match self {
            Failure::Core(e) => NopStatus::of(e),
            Failure::Null(_) => NopStatus::NullPointer,
            Failure::Handle(_) => NopStatus::InvalidHandle,
        }
    }

    fn message(&self) -> String {
        match self {
            Failure::Core(e) => e.to_string(),
            Failure::Null(what) => format!("null pointer: {what} must not be NULL"),
            Failure::Handle(why) => format!("invalid handle: {why}"),
        }
    }
}

pub(crate) type Checked<T> = std::result::Result<T, Failure>;

std::thread_local! {
    /// The latest failure of this thread: its status and message (NUL-terminated).
    static LAST: RefCell<Option<(NopStatus, CString)>> = const { RefCell::new(None) };
}

fn record(function: &str, failure: &Failure) -> NopStatus {
    let status = failure.status();
    let text = format!("{function}: {}", failure.message()).replace('\0', "\\0");
    let text = CString::new(text).unwrap_or_default();
    LAST.with(|l| *l.borrow_mut() = Some((status, text)));
    status
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".to_string()
    }
}

/// Run the body of the entry point `function`: its result as a status, a
/// failure's message kept for this thread, a panic caught (an internal error).
/// On success nothing is allocated and the last error is left as it was.
pub(crate) fn guard(function: &'static str, body: impl FnOnce() -> Checked<()>) -> NopStatus {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => NopStatus::Ok,
        Ok(Err(failure)) => record(function, &failure),
        Err(payload) => record(function, &Failure::Core(NopError::Internal { message: panic_message(payload.as_ref()) })),
    }
}

/// The values of the array argument `what` (`len` of them, `expected` required).
///
/// # Safety
/// A non-NULL `ptr` points at `len` readable doubles.
pub(crate) unsafe fn input<'a>(ptr: *const f64, len: usize, expected: usize, what: &'static str) -> Checked<&'a [f64]> {
    if ptr.is_null() {
        return Err(Failure::Null(what));
    }
    nop_core::error::check_len(what, len, expected)?;
    if !ptr.is_aligned() {
        return Err(NopError::input(what, "a double array aligned to 8 bytes").into());
    }
    // SAFETY: non-NULL, aligned, and the caller vouches for `len` (= expected) values.
    Ok(unsafe { std::slice::from_raw_parts(ptr, expected) })
}

/// The output array `what` (`len` values, `expected` required): doubles, or
/// bools (`determined`).
///
/// # Safety
/// A non-NULL `ptr` points at `len` writable values that nothing else reads meanwhile.
pub(crate) unsafe fn output<'a, T>(ptr: *mut T, len: usize, expected: usize, what: &'static str) -> Checked<&'a mut [T]> {
    if ptr.is_null() {
        return Err(Failure::Null(what));
    }
    nop_core::error::check_len(what, len, expected)?;
    if !ptr.is_aligned() {
        return Err(NopError::input(what, format!("an array aligned to {} bytes", std::mem::align_of::<T>())).into());
    }
    // SAFETY: as in `input`, and writable.
    Ok(unsafe { std::slice::from_raw_parts_mut(ptr, expected) })
}

/// Write `value` through the out-pointer `what`.
///
/// # Safety
/// A non-NULL `ptr` points at a writable `T`.
pub(crate) unsafe fn write<T>(ptr: *mut T, value: T, what: &'static str) -> Checked<()> {
    if ptr.is_null() {
        return Err(Failure::Null(what));
    }
    if !ptr.is_aligned() {
        return Err(NopError::input(what, "an aligned pointer").into());
    }
    // SAFETY: non-NULL and aligned; the caller vouches it is writable.
    unsafe { ptr.write(value) };
    Ok(())
}

/// The bytes of a document argument (`len` bytes, not NUL-terminated).
///
/// # Safety
/// A non-NULL `ptr` points at `len` readable bytes.
pub(crate) unsafe fn bytes<'a>(ptr: *const c_char, len: usize, what: &'static str) -> Checked<&'a [u8]> {
    if ptr.is_null() {
        return Err(Failure::Null(what));
    }
    if len > isize::MAX as usize {
        return Err(NopError::Shape { what: what.into(), expected: isize::MAX as usize, got: len }.into());
    }
    // SAFETY: non-NULL; the caller vouches for `len` bytes.
    Ok(unsafe { std::slice::from_raw_parts(ptr.cast::<u8>(), len) })
}

/// A NUL-terminated UTF-8 name or path, `None` for NULL; text that is not
/// UTF-8 is a `NopError::Config` on `field`.
///
/// # Safety
/// A non-NULL `ptr` points at a NUL-terminated string.
pub(crate) unsafe fn name<'a>(ptr: *const c_char, field: &'static str) -> Checked<Option<&'a str>> {
    if ptr.is_null() {
        return Ok(None);
    }
    // SAFETY: the caller vouches for the NUL.
    let s = unsafe { CStr::from_ptr(ptr) };
    s.to_str().map(Some).map_err(|e| NopError::config(field, String::from_utf8_lossy(s.to_bytes()), format!("UTF-8 text ({e})")).into())
}

/// The message of this thread's latest failed call (NUL-terminated UTF-8,
/// "" when none has failed). Each thread has its own, like `errno`: a call
/// that succeeds leaves it as it was, the next failure on the thread replaces
/// it. The pointer stays valid until then; copy the text to keep it.
#[no_mangle]
pub extern "C" fn nop_last_error_message() -> *const c_char {
    LAST.with(|l| match &*l.borrow() {
        Some((_, text)) => text.as_ptr(),
        None => c"".as_ptr(),
    })
}

/// The status of this thread's latest failed call (`NOP_STATUS_OK` when none has failed).
#[no_mangle]
pub extern "C" fn nop_last_error_status() -> NopStatus {
    LAST.with(|l| l.borrow().as_ref().map_or(NopStatus::Ok, |(s, _)| *s))
}

/// The name of a status value, as in nop.h ("NOP_STATUS_SHAPE_ERROR"), or
/// "NOP_STATUS_UNKNOWN" for a value that is none (a static string).
#[no_mangle]
pub extern "C" fn nop_status_name(status: i32) -> *const c_char {
    NopStatus::ALL.iter().find(|s| **s as i32 == status).map_or(c"NOP_STATUS_UNKNOWN", |s| s.name()).as_ptr()
}
