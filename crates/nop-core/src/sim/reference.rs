//! Reference trajectories q_d(t) with their derivatives.

use crate::error::{check_len, NopError, Result};
use crate::robot::model::Model;
use crate::sim::config::SimConfig;

/// A desired joint trajectory.
#[derive(Clone, Debug, PartialEq)]
pub enum Reference {
    /// `q_d(t) = q_0 + A sin(ω t + φ_j)`, the paper's reference.
    Sinusoid {
        /// q_0 per joint, rad.
        offset: Vec<f64>,
        /// A, rad.
        amplitude: f64,
        /// ω, rad/s.
        frequency: f64,
        /// φ_j per joint, rad.
        phases: Vec<f64>,
    },
    /// Samples on the step grid (row k at t = k·dt, row-major `rows × nv`).
    /// [`eval`](Reference::eval) holds the last row after the end; a command
    /// whose target time is past it is refused ([`Reference::check_covers`]).
    Table {
        /// Grid step, s.
        dt: f64,
        /// Desired positions, rad.
        q: Vec<f64>,
        /// Desired velocities, rad/s.
        v: Vec<f64>,
        /// Desired accelerations, rad/s².
        a: Vec<f64>,
        /// Joints per row.
        nv: usize,
    },
}

impl Reference {
    /// The paper's sinusoid with the parameters of `config`.
    pub fn from_config(config: &SimConfig, model: &Model) -> Reference {
        let n = model.nv();
        let phases = if config.reference_phases.is_empty() {
            (0..n).map(|j| if n > 1 { std::f64::consts::FRAC_PI_2 * j as f64 / (n - 1) as f64 } else { 0.0 }).collect()
        } else {
            config.reference_phases.clone()
        };
        let offset = if config.reference_offset.is_empty() { vec![0.0; n] } else { config.reference_offset.clone() };
        Reference::Sinusoid { offset, amplitude: config.reference_amplitude, frequency: config.reference_frequency, phases }
    }

    /// A tabulated reference; `q`, `v`, `a` are `rows × nv` row-major.
    pub fn table(dt: f64, q: Vec<f64>, v: Vec<f64>, a: Vec<f64>, nv: usize) -> Result<Reference> {
        if nv == 0 || q.is_empty() || !q.len().is_multiple_of(nv) {
            return Err(NopError::Shape { what: "reference q".into(), expected: nv.max(1), got: q.len() });
        }
        check_len("reference v", v.len(), q.len())?;
        check_len("reference a", a.len(), q.len())?;
        if let Some(x) = q.iter().chain(&v).chain(&a).find(|x| !x.is_finite()) {
            return Err(NopError::config("reference", x, "finite numbers"));
        }
        Ok(Reference::Table { dt, q, v, a, nv })
    }

    /// A table's last time, s (its last row at (rows − 1)·dt); `None` for a sinusoid (it covers every t).
    pub fn end_time(&self) -> Option<f64> {
        match self {
            Reference::Sinusoid { .. } => None,
            Reference::Table { dt, q, nv, .. } => Some((q.len() / nv - 1) as f64 * dt),
        }
    }

    /// Refuse a time `t` a table does not cover (its row, the nearest k·dt,
    /// is past the last): an [`NopError::Input`] naming `t` and the table's end.
    /// `what` says which time it is (the command's t + D).
    #[inline]
    pub fn check_covers(&self, t: f64, what: &str) -> Result<()> {
        if let Reference::Table { dt, q, nv, .. } = self {
            let rows = q.len() / nv;
            if (t / dt).round() > (rows - 1) as f64 {
                return Err(NopError::input(
                    "t",
                    format!(
                        "a time the reference table covers: {what} is t = {t} s, past its last row {} (t = {} s); give a table (and config.duration) that covers the loop, or command_to() with setpoints of your own",
                        rows - 1,
                        (rows - 1) as f64 * dt
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Number of joints.
    pub fn nv(&self) -> usize {
        match self {
            Reference::Sinusoid { offset, .. } => offset.len(),
            Reference::Table { nv, .. } => *nv,
        }
    }

    /// Row s of `rows` (each 3nv wide: `[q_d, q̇_d, q̈_d]`) at `start + s·dt`:
    /// the reference the Case 1 operator and its labels read over the horizon.
    pub fn fill_rows(&self, start: f64, dt: f64, rows: &mut [f64]) {
        let n = self.nv();
        if n == 0 {
            return;
        }
        for (s, row) in rows.chunks_exact_mut(3 * n).enumerate() {
            let (q, rest) = row.split_at_mut(n);
            let (v, a) = rest.split_at_mut(n);
            self.eval(start + s as f64 * dt, q, v, a);
        }
    }

    /// Desired position, velocity and acceleration at time `t`.
    #[inline]
    pub fn eval(&self, t: f64, q: &mut [f64], v: &mut [f64], a: &mut [f64]) {
        match self {
            Reference::Sinusoid { offset, amplitude, frequency, phases } => {
                for j in 0..offset.len() {
                    let (s, c) = (frequency * t + phases[j]).sin_cos();
                    q[j] = offset[j] + amplitude * s;
                    v[j] = amplitude * frequency * c;
                    a[j] = -amplitude * frequency * frequency * s;
                }
            }
            Reference::Table { dt, q: tq, v: tv, a: ta, nv } => {
                let rows = tq.len() / nv;
                let k = ((t / dt).round().max(0.0) as usize).min(rows - 1);
                let r = k * nv..(k + 1) * nv;
                q.copy_from_slice(&tq[r.clone()]);
                v.copy_from_slice(&tv[r.clone()]);
                a.copy_from_slice(&ta[r]);
            }
        }
    }
}
