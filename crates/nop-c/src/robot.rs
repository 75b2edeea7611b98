//! Robots: a URDF (text or path) or the bundled xArm6 as an immutable model,
//! and nop's own plant step on it.

use std::ffi::c_char;
use std::sync::Arc;

use nop_core::limits::{MAX_DT, MIN_DT};
use nop_core::{Model, NopError};

use crate::handle::Table;
use crate::status::{bytes, guard, input, name, write, Checked, Failure, NopStatus};

/// A robot: the immutable model the controller and the predictor believe in
/// (nop's `Model`). Opaque: copy it by value; zero is no robot. Freeing it
/// while compensators made from it live is fine (they share the model).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NopRobot {
    /// The handle (not a pointer): 0 is none.
    pub id: u64,
}

pub(crate) static ROBOTS: Table<Model> = Table::new(1, "robot");

pub(crate) fn robot(handle: NopRobot) -> Checked<Arc<Model>> {
    ROBOTS.get(handle.id)
}

/// # Safety
/// `out` is NULL or writable.
unsafe fn made(out: *mut NopRobot, make: impl FnOnce() -> Checked<Model>) -> Checked<()> {
    // SAFETY: the caller's contract.
    unsafe { write(out, NopRobot::default(), "out")? };
    let id = ROBOTS.insert(make()?);
    // SAFETY: as above (checked non-NULL and aligned).
    unsafe { out.write(NopRobot { id }) };
    Ok(())
}

/// A robot from URDF text: `len` bytes at `text` (UTF-8, no NUL needed).
/// Errors: `NOP_STATUS_URDF_ERROR` naming the joint or link (or the byte
/// that is not UTF-8), `NOP_STATUS_NULL_POINTER`. `*out` is zero on failure.
///
/// # Safety
/// `text` points at `len` readable bytes; `out` at a writable `NopRobot`.
#[no_mangle]
pub unsafe extern "C" fn nop_robot_from_urdf_text(text: *const c_char, len: usize, out: *mut NopRobot) -> NopStatus {
    guard("nop_robot_from_urdf_text", || unsafe {
        made(out, || {
            let text = bytes(text, len, "text")?;
            let text = std::str::from_utf8(text).map_err(|e| NopError::urdf("<string>", format!("not UTF-8 text: {e}")))?;
            Ok(Model::from_urdf_str(text)?)
        })
    })
}

/// A robot from the URDF file at `path` (NUL-terminated). Errors:
/// `NOP_STATUS_URDF_ERROR` naming the file (unreadable, or its joint or
/// link), `NOP_STATUS_CONFIG_ERROR` for a path that is not UTF-8.
///
/// # Safety
/// `path` is a NUL-terminated string; `out` points at a writable `NopRobot`.
#[no_mangle]
pub unsafe extern "C" fn nop_robot_from_urdf_path(path: *const c_char, out: *mut NopRobot) -> NopStatus {
    guard("nop_robot_from_urdf_path", || unsafe {
        made(out, || {
            let path = name(path, "path")?.ok_or(Failure::Null("path"))?;
            Ok(Model::from_urdf_file(path)?)
        })
    })
}

/// The bundled UFactory xArm6 (the paper's robot).
///
/// # Safety
/// `out` points at a writable `NopRobot`.
#[no_mangle]
pub unsafe extern "C" fn nop_robot_xarm6(out: *mut NopRobot) -> NopStatus {
    guard("nop_robot_xarm6", || unsafe { made(out, || Ok(nop_core::robot::bundled::xarm6())) })
}

/// The robot's velocity dimension nv: a state x = [q, q̇] has 2nv values, an input nv.
///
/// # Safety
/// `out` points at a writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn nop_robot_nv(robot: NopRobot, out: *mut usize) -> NopStatus {
    guard("nop_robot_nv", || unsafe { write(out, self::robot(robot)?.nv(), "out") })
}

/// One RK4 step of `dt` s of the robot as a plant, ẋ = [q̇, forward_dynamics(q, q̇, τ)],
/// in place on `x` = [q, q̇] (`x_len` = 2nv) with `tau` (`tau_len` = nv) held:
/// nop's own plant step (Python's `Robot.rk4_step`), for a loop that needs
/// nop's plant. `dt` in [1e-6, 1] s. A non-finite input, or a step that
/// leaves the state non-finite, is an error and leaves `x` as it was.
///
/// # Safety
/// `x` points at `x_len` writable doubles, `tau` at `tau_len` readable ones.
#[no_mangle]
pub unsafe extern "C" fn nop_robot_rk4_step(
    robot: NopRobot,
    x: *mut f64,
    x_len: usize,
    tau: *const f64,
    tau_len: usize,
    dt: f64,
) -> NopStatus {
    guard("nop_robot_rk4_step", || unsafe {
        let model = self::robot(robot)?;
        let n = model.nv();
        let x = crate::status::output(x, x_len, 2 * n, "x")?;
        let tau = input(tau, tau_len, n, "tau")?;
        if !(dt.is_finite() && (MIN_DT..=MAX_DT).contains(&dt)) {
            return Err(NopError::config("dt", dt, format!("a step in [{MIN_DT}, {MAX_DT}] s")).into());
        }
        for (what, values) in [("x", &*x), ("tau", tau)] {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(NopError::input(what, format!("finite values, got {} at index {i}", values[i])).into());
            }
        }
        let mut next = x.to_vec();
        nop_core::sim::Dynamics::new(&model, dt).rk4_step(&mut next, tau);
        if let Some(i) = next.iter().position(|v| !v.is_finite()) {
            return Err(NopError::Divergence { time: dt, step: 1, message: format!("the state's value {i} became {}", next[i]) }.into());
        }
        x.copy_from_slice(&next);
        Ok(())
    })
}

/// Free the robot (compensators made from it keep their model). Freeing it
/// twice, or a zero handle, is `NOP_STATUS_INVALID_HANDLE`.
#[no_mangle]
pub extern "C" fn nop_robot_free(robot: NopRobot) -> NopStatus {
    guard("nop_robot_free", || ROBOTS.remove(robot.id))
}
