//! The paper's baseline predictor: Picard iteration with the trapezoid rule.

use crate::error::{NopError, Result};
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Dynamics;
use crate::sim::predictor::Predictor;

/// Solves `P(θ) = X(T_i) + ∫_{−D}^{θ} f(P(s), U(T_i + s)) ds` by successive
/// approximation on a grid of N·M sub-steps (M per time step, inputs held):
/// `P⁰ ≡ X(T_i)`, `P^{j+1}_{m+1} = P^{j+1}_m + h/2 (f(P^j_m, u) + f(P^j_{m+1}, u))`,
/// until `max |P^{j+1} − P^j| < tolerance`. Its fixed point is the trapezoid
/// solution, second order in h = dt/M. Cost per iteration: one forward-dynamics
/// factorisation per node (N·M + 1), with a second cheap solve at the N − 1
/// step boundaries, where the held input changes.
#[derive(Clone, Debug)]
pub struct PicardPredictor {
    substeps: usize,
    tolerance: f64,
    max_iterations: usize,
    path: Vec<f64>,
    next: Vec<f64>,
    /// f at each node with the input of the sub-interval that starts there.
    rhs_after: Vec<f64>,
    /// f at each node with the input of the sub-interval that ends there.
    rhs_before: Vec<f64>,
    /// Iterations used by each prediction.
    pub iterations: Vec<usize>,
}

impl PicardPredictor {
    /// A predictor with M = `substeps`, stopping `tolerance` and an iteration cap.
    pub fn new(substeps: usize, tolerance: f64, max_iterations: usize) -> Self {
        PicardPredictor { substeps: substeps.max(1), tolerance, max_iterations, path: vec![], next: vec![], rhs_after: vec![], rhs_before: vec![], iterations: vec![] }
    }
}

impl Predictor for PicardPredictor {
    fn name(&self) -> &str {
        "picard"
    }

    fn predict(&mut self, dynamics: &mut Dynamics, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        let w = measurement.len();
        let (n, m) = (history.len(), self.substeps);
        let nodes = n * m + 1;
        if self.path.len() != nodes * w {
            self.path = vec![0.0; nodes * w];
            self.next = vec![0.0; nodes * w];
            self.rhs_after = vec![0.0; nodes * w];
            self.rhs_before = vec![0.0; nodes * w];
        }
        for node in 0..nodes {
            self.path[node * w..(node + 1) * w].copy_from_slice(measurement);
        }
        let h = dynamics.dt / m as f64;
        for iteration in 1..=self.max_iterations {
            // f at every node; a node on a step boundary sees two inputs.
            for node in 0..nodes {
                let x = &self.path[node * w..(node + 1) * w];
                let row = node * w..(node + 1) * w;
                let after = (node < nodes - 1).then(|| history.get(node / m));
                let before = (node > 0).then(|| history.get((node - 1) / m));
                match (before, after) {
                    (Some(b), Some(a)) if node % m == 0 => {
                        let (ra, rb) = (&mut self.rhs_after[row.clone()], &mut self.rhs_before[row]);
                        dynamics.derivative_pair(x, a, b, ra, rb);
                    }
                    (Some(b), Some(_)) => {
                        // Inside a step: one input on both sides.
                        dynamics.derivative(x, b, &mut self.rhs_before[row.clone()]);
                        let (before, after) = (&self.rhs_before[row.clone()], &mut self.rhs_after[row]);
                        after.copy_from_slice(before);
                    }
                    (Some(b), None) => dynamics.derivative(x, b, &mut self.rhs_before[row]),
                    (None, Some(a)) => dynamics.derivative(x, a, &mut self.rhs_after[row]),
                    (None, None) => {}
                }
            }
            self.next[..w].copy_from_slice(measurement);
            let mut change: f64 = 0.0;
            for node in 0..nodes - 1 {
                for i in 0..w {
                    let value = self.next[node * w + i] + 0.5 * h * (self.rhs_after[node * w + i] + self.rhs_before[(node + 1) * w + i]);
                    self.next[(node + 1) * w + i] = value;
                    change = change.max((value - self.path[(node + 1) * w + i]).abs());
                }
            }
            std::mem::swap(&mut self.path, &mut self.next);
            if !change.is_finite() {
                return Err(NopError::Divergence { time: t, step: (t / dynamics.dt).round() as usize, message: format!("Picard iteration {iteration} produced a non-finite prediction") });
            }
            if change < self.tolerance {
                self.iterations.push(iteration);
                z.copy_from_slice(&self.path[(nodes - 1) * w..]);
                return Ok(());
            }
        }
        Err(NopError::Divergence {
            time: t,
            step: (t / dynamics.dt).round() as usize,
            message: format!("Picard iteration did not reach tolerance {} in {} iterations (raise picard_max_iterations or lower the delay)", self.tolerance, self.max_iterations),
        })
    }

    fn notes(&self) -> Vec<String> {
        if self.iterations.is_empty() {
            return vec![];
        }
        let mean = self.iterations.iter().sum::<usize>() as f64 / self.iterations.len() as f64;
        let max = self.iterations.iter().max().unwrap();
        vec![format!("picard: {mean:.1} iterations on average, {max} at most")]
    }
}
