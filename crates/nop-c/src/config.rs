//! Loop configurations: nop's `SimConfig` from JSON (the fields of
//! `nop.Config`, `nop.describe_config()`), checked field by field.

use std::ffi::c_char;
use std::sync::Arc;

use nop_core::sim::SimConfig;
use nop_core::{NopError, Params};

use crate::handle::Table;
use crate::status::{bytes, guard, write, Checked, NopStatus};

/// A loop configuration (nop's `SimConfig`: dt, delay, gains, clip, predictor
/// step, ...). Opaque: copy it by value; zero is none. A compensator keeps a
/// copy: freeing the config after making one is fine.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NopConfig {
    /// The handle (not a pointer): 0 is none.
    pub id: u64,
}

pub(crate) static CONFIGS: Table<SimConfig> = Table::new(2, "config");

pub(crate) fn config(handle: NopConfig) -> Checked<Arc<SimConfig>> {
    CONFIGS.get(handle.id)
}

/// # Safety
/// `out` is NULL or writable.
unsafe fn made(out: *mut NopConfig, make: impl FnOnce() -> Checked<SimConfig>) -> Checked<()> {
    // SAFETY: the caller's contract.
    unsafe { write(out, NopConfig::default(), "out")? };
    let id = CONFIGS.insert(make()?);
    // SAFETY: checked non-NULL and aligned above.
    unsafe { out.write(NopConfig { id }) };
    Ok(())
}

/// The default configuration (the paper's: dt = 1 ms, D = 0.2 s, ...).
///
/// # Safety
/// `out` points at a writable `NopConfig`.
#[no_mangle]
pub unsafe extern "C" fn nop_config_default(out: *mut NopConfig) -> NopStatus {
    guard("nop_config_default", || unsafe { made(out, || Ok(SimConfig::default())) })
}

/// A configuration from a JSON object of fields (`len` bytes of UTF-8 at
/// `text`): the defaults with those fields replaced, as `nop.Config(**fields)`
/// and `Config.from_json` read it. An unknown field, an ill-typed value or
/// text that is not a JSON object is `NOP_STATUS_CONFIG_ERROR` naming the
/// field; ranges are checked against the robot when a compensator is made.
///
/// # Safety
/// `text` points at `len` readable bytes; `out` at a writable `NopConfig`.
#[no_mangle]
pub unsafe extern "C" fn nop_config_from_json(text: *const c_char, len: usize, out: *mut NopConfig) -> NopStatus {
    guard("nop_config_from_json", || unsafe {
        made(out, || {
            let text = bytes(text, len, "text")?;
            let text = std::str::from_utf8(text)
                .map_err(|e| NopError::config(SimConfig::WHAT, String::from_utf8_lossy(text), format!("UTF-8 JSON text ({e})")))?;
            Ok(SimConfig::from_json(text)?)
        })
    })
}

/// The control period dt, s.
///
/// # Safety
/// `out` points at a writable double.
#[no_mangle]
pub unsafe extern "C" fn nop_config_dt(config: NopConfig, out: *mut f64) -> NopStatus {
    guard("nop_config_dt", || unsafe { write(out, self::config(config)?.dt, "out") })
}

/// The input delay D, s (its mean, with a varying delay).
///
/// # Safety
/// `out` points at a writable double.
#[no_mangle]
pub unsafe extern "C" fn nop_config_delay(config: NopConfig, out: *mut f64) -> NopStatus {
    guard("nop_config_delay", || unsafe { write(out, self::config(config)?.delay, "out") })
}

/// Free the configuration. Twice, or a zero handle: `NOP_STATUS_INVALID_HANDLE`.
#[no_mangle]
pub extern "C" fn nop_config_free(config: NopConfig) -> NopStatus {
    guard("nop_config_free", || CONFIGS.remove(config.id))
}
