//! The paper's baseline predictor: Picard iteration with the trapezoid rule.

use crate::error::{NopError, Result};
use crate::sim::config::SimConfig;
use crate::sim::delay_line::DelayLine;
use crate::sim::integrator::Integrate;
use crate::sim::predictor::{input_moments, Plant, Predictor};

/// Solves `P(θ) = X(T_i) + ∫_{−D}^{θ} f(P(s), U(T_i + s)) ds` by successive
/// approximation on a grid of intervals: the delay is cut into predictor steps
/// of k plant steps (`predictor_step`, default k = 1: dt), each cut into
/// M = `substeps` intervals of length h. `P⁰ ≡ X(T_i)`,
/// `P^{j+1}_{m+1} = P^{j+1}_m + h/2 (f(P^j_m, ū_a) + f(P^j_{m+1}, ū_b))`, until
/// `max |P^{j+1} − P^j| < tolerance`. With k = 1 the inputs are the held ones
/// (ū_a = ū_b = u) and the fixed point is the trapezoid solution, second
/// order in h = dt/M. With k > 1 an interval spans several held inputs, which
/// enter through their moments m₀, m₁ over it (`input_moments`):
/// ū_a = 2(m₀ − m₁), ū_b = 2m₁, so that the trapezoid rule integrates
/// B(s)u(s) exactly when B varies linearly over the interval (the robot is
/// affine in τ). Cost per iteration: one forward-dynamics factorisation per
/// node, with a second cheap solve where the inputs on its two sides differ.
#[derive(Clone, Debug)]
pub struct PicardPredictor {
    substeps: usize,
    steps: usize,
    tolerance: f64,
    max_iterations: usize,
    path: Vec<f64>,
    next: Vec<f64>,
    /// f at each node with the input of the interval that starts there.
    rhs_after: Vec<f64>,
    /// f at each node with the input of the interval that ends there.
    rhs_before: Vec<f64>,
    /// Per interval: its input at the left node, at the right node, its length.
    input_left: Vec<f64>,
    input_right: Vec<f64>,
    length: Vec<f64>,
    scratch: Vec<f64>,
    /// Iterations used by the predictions so far (counts, not a list: a loop that runs for
    /// days holds the same few bytes, and a prediction allocates nothing).
    pub iterations: IterationCounts,
}

/// How many iterations the predictions of a [`PicardPredictor`] used.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IterationCounts {
    /// Predictions that reached the tolerance.
    pub predictions: u64,
    /// Their iterations, summed.
    pub total: u64,
    /// The most any one used.
    pub max: usize,
}

impl IterationCounts {
    /// One prediction's `iterations`.
    #[inline]
    pub fn add(&mut self, iterations: usize) {
        self.predictions += 1;
        self.total += iterations as u64;
        self.max = self.max.max(iterations);
    }

    /// Mean iterations per prediction (NaN before the first).
    pub fn mean(&self) -> f64 {
        self.total as f64 / self.predictions as f64
    }
}

impl PicardPredictor {
    /// A predictor with M = `substeps` per plant step, stopping `tolerance` and an iteration cap.
    pub fn new(substeps: usize, tolerance: f64, max_iterations: usize) -> Self {
        PicardPredictor::with_steps(1, substeps, tolerance, max_iterations)
    }

    /// A predictor on a grid of `steps` plant steps per predictor step, each cut into `substeps` intervals.
    pub fn with_steps(steps: usize, substeps: usize, tolerance: f64, max_iterations: usize) -> Self {
        PicardPredictor {
            substeps: substeps.max(1),
            steps: steps.max(1),
            tolerance,
            max_iterations,
            path: vec![],
            next: vec![],
            rhs_after: vec![],
            rhs_before: vec![],
            input_left: vec![],
            input_right: vec![],
            length: vec![],
            scratch: vec![],
            iterations: IterationCounts::default(),
        }
    }

    /// The predictor of `config` (predictor_step, picard_substeps, tolerance, cap).
    pub fn from_config(config: &SimConfig) -> Self {
        PicardPredictor::with_steps(
            config.predictor_step_steps(),
            config.picard_substeps,
            config.picard_tolerance,
            config.picard_max_iterations,
        )
    }

    /// The inputs and lengths of every interval of the grid.
    fn stage_inputs(&mut self, history: &DelayLine, nv: usize, dt: f64) {
        let (n, k, m) = (history.len(), self.steps, self.substeps);
        let mut interval = 0;
        let mut start = 0;
        while start < n {
            let end = (start + k).min(n);
            let span = (end - start) as f64 / m as f64;
            for sub in 0..m {
                let row = interval * nv..(interval + 1) * nv;
                if k == 1 {
                    self.input_left[row.clone()].copy_from_slice(history.get(start));
                    self.input_right[row].copy_from_slice(history.get(start));
                    self.length[interval] = dt / m as f64;
                } else {
                    let lo = start as f64 + sub as f64 * span;
                    let (m0, m1) = (&mut self.input_left[row.clone()], &mut self.input_right[row]);
                    input_moments(history, lo, lo + span, m0, m1, &mut self.scratch);
                    for (a, b) in m0.iter_mut().zip(m1.iter_mut()) {
                        *a = 2.0 * (*a - *b);
                        *b *= 2.0;
                    }
                    self.length[interval] = span * dt;
                }
                interval += 1;
            }
            start = end;
        }
    }

    /// The trait's `predict`, generic over the flow (the robot's `Dynamics`, a
    /// system's `Flow`): a concrete predictor is called without naming its plant.
    pub fn predict<F: Integrate>(
        &mut self,
        dynamics: &mut F,
        measurement: &[f64],
        history: &DelayLine,
        t: f64,
        z: &mut [f64],
    ) -> Result<()> {
        let w = measurement.len();
        // The input width (nv for a robot, whose states have 2nv components).
        let nv = history.width();
        let (n, m) = (history.len(), self.substeps);
        let intervals = n.div_ceil(self.steps) * m;
        let nodes = intervals + 1;
        if self.path.len() != nodes * w {
            self.path = vec![0.0; nodes * w];
            self.next = vec![0.0; nodes * w];
            self.rhs_after = vec![0.0; nodes * w];
            self.rhs_before = vec![0.0; nodes * w];
            self.input_left = vec![0.0; intervals * nv];
            self.input_right = vec![0.0; intervals * nv];
            self.length = vec![0.0; intervals];
            self.scratch = vec![0.0; nv];
        }
        let dt = dynamics.step_length();
        self.stage_inputs(history, nv, dt);
        for node in 0..nodes {
            self.path[node * w..(node + 1) * w].copy_from_slice(measurement);
        }
        // With held inputs (k = 1), nodes inside a plant step see one input on both sides.
        let inside = |node: usize| self.steps == 1 && !node.is_multiple_of(m);
        for iteration in 1..=self.max_iterations {
            for node in 0..nodes {
                let x = &self.path[node * w..(node + 1) * w];
                let row = node * w..(node + 1) * w;
                let after = (node < nodes - 1).then(|| &self.input_left[node * nv..(node + 1) * nv]);
                let before = (node > 0).then(|| &self.input_right[(node - 1) * nv..node * nv]);
                match (before, after) {
                    (Some(b), Some(_)) if inside(node) => {
                        dynamics.derivative(x, b, &mut self.rhs_before[row.clone()]);
                        let (before, after) = (&self.rhs_before[row.clone()], &mut self.rhs_after[row]);
                        after.copy_from_slice(before);
                    }
                    (Some(b), Some(a)) => {
                        let (ra, rb) = (&mut self.rhs_after[row.clone()], &mut self.rhs_before[row]);
                        dynamics.derivative_pair(x, a, b, ra, rb);
                    }
                    (Some(b), None) => dynamics.derivative(x, b, &mut self.rhs_before[row]),
                    (None, Some(a)) => dynamics.derivative(x, a, &mut self.rhs_after[row]),
                    (None, None) => {}
                }
            }
            self.next[..w].copy_from_slice(measurement);
            let mut change: f64 = 0.0;
            let mut finite = true;
            for node in 0..nodes - 1 {
                let h = self.length[node];
                for i in 0..w {
                    let value = self.next[node * w + i] + 0.5 * h * (self.rhs_after[node * w + i] + self.rhs_before[(node + 1) * w + i]);
                    self.next[(node + 1) * w + i] = value;
                    // f64::max drops NaN, so non-finite values are tracked apart.
                    finite &= value.is_finite();
                    change = change.max((value - self.path[(node + 1) * w + i]).abs());
                }
            }
            std::mem::swap(&mut self.path, &mut self.next);
            if !finite || !change.is_finite() {
                return Err(NopError::Divergence {
                    time: t,
                    step: (t / dt).round() as usize,
                    message: format!("Picard iteration {iteration} produced a non-finite prediction"),
                });
            }
            if change < self.tolerance {
                self.iterations.add(iteration);
                z.copy_from_slice(&self.path[(nodes - 1) * w..]);
                return Ok(());
            }
        }
        Err(NopError::Divergence {
            time: t,
            step: (t / dt).round() as usize,
            message: format!(
                "Picard iteration did not reach tolerance {} in {} iterations (raise picard_max_iterations or lower the delay)",
                self.tolerance, self.max_iterations
            ),
        })
    }
}

impl<P: Plant> Predictor<P> for PicardPredictor {
    fn name(&self) -> &str {
        "picard"
    }

    #[inline]
    fn predict(&mut self, flow: &mut P::Flow<'_>, measurement: &[f64], history: &DelayLine, t: f64, z: &mut [f64]) -> Result<()> {
        PicardPredictor::predict(self, flow, measurement, history, t, z)
    }

    fn notes(&self) -> Vec<String> {
        let counts = self.iterations;
        if counts.predictions == 0 {
            return vec![];
        }
        vec![format!("picard: {:.1} iterations on average, {} at most", counts.mean(), counts.max)]
    }
}
