//! One exported neural operator (P̂ or M̂) behind an ONNX Runtime session.
//!
//! I/O contract (written by `nop.operators.export`, float32, batch axis first):
//! - `measurement` (B, 2nv): X(T_i) = [q, q̇];
//! - `input_history` (B, N, nv): U(T_i − D) … U(T_i − dt), oldest first;
//! - case 1 only: `reference` (B, H+1, 3nv): [q_d, q̇_d, q̈_d] at T_i + D + s·dt;
//! - output case 2: `prediction` (B, 2nv) ≈ X(T_i + D);
//! - output case 1: `horizon` (B, H+1, 2nv): Ẑ(T_i + s·dt), s = 0 … H;
//! - a residual operator (case 2, card field `residual`) also takes
//!   `coarse_prediction` (B, 2nv), the coarse numerical predictor's P(0), and
//!   returns `correction` (B, 2nv), added to it in float64;
//! - a delay-input P̂ (case 2, card field `delay_input`) also takes `delay`
//!   (B, 1), the prediction horizon L·dt in s, with `input_history`
//!   (B, N_max, nv) padded as `sim::delay::pad_history` pads it.
//!
//! Normalisation is inside the graph, so inputs and outputs are in SI units.
//!
//! Two inference paths run the graph ([`Inference`]): ONNX Runtime, and nop's
//! own evaluator ([`crate::neural::native`]), without ONNX Runtime's fixed
//! cost per call. The card's field `inference` says which runs by default; the
//! caller's [`OperatorOptions::inference`] overrides it.

use std::path::{Path, PathBuf};

use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::TensorRef;

use crate::error::{NopError, Result};
use crate::neural::card::{Inference, ModelCard};
use crate::neural::native::NativeGraph;
use crate::neural::{onnx, runtime};

/// Where to find the model and how to run it.
#[derive(Clone, Debug)]
pub struct OperatorOptions {
    /// The .onnx file; its card is the .json beside it.
    pub model: PathBuf,
    /// ONNX Runtime intra-op threads for this session. Default 1 (one core per
    /// closed loop; parallel rollouts use one session per worker).
    pub threads: usize,
    /// The ONNX Runtime library; default [`runtime::find_library`].
    pub library: Option<PathBuf>,
    /// The inference path; default `None`: the card's (`inference`, itself
    /// ONNX Runtime when absent). The native path runs on the calling thread
    /// (`threads` is ONNX Runtime's) and needs no ONNX Runtime.
    pub inference: Option<Inference>,
}

impl OperatorOptions {
    /// Defaults for `model`: its own card, one thread, the library found automatically, the card's inference path.
    pub fn new(model: impl Into<PathBuf>) -> Self {
        OperatorOptions { model: model.into(), threads: 1, library: None, inference: None }
    }
}

/// What evaluates the graph.
enum Engine {
    Ort(Box<Session>),
    /// The graph compiled for batch 1, the file as read (compiled again for batches), and the
    /// graph of the last fleet size [`Operator::evaluate_rows`] ran.
    Native {
        graph: Box<NativeGraph>,
        model: Box<onnx::Model>,
        fleet: Option<Box<NativeGraph>>,
    },
}

/// A loaded operator: an ONNX Runtime session or a native graph, its card and f32 staging buffers.
pub struct Operator {
    engine: Engine,
    /// The model card (checked against the .onnx file's hash at load).
    pub card: ModelCard,
    path: PathBuf,
    threads: usize,
    measurement: Vec<f32>,
    history: Vec<f32>,
    /// The reference (case 1), the coarse prediction (residual) or the delay (delay-input P̂), else empty.
    extra: Vec<f32>,
    /// [`Operator::evaluate_rows`]'s staging: measurement, history, extra of every row.
    rows_staging: [Vec<f32>; 3],
}

impl std::fmt::Debug for Operator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Operator")
            .field("path", &self.path)
            .field("case", &self.card.case)
            .field("inference", &self.inference())
            .field("threads", &self.threads)
            .finish()
    }
}

impl Operator {
    /// Load `options.model` after checking its card: the card's format, the
    /// .onnx file's sha256 against the card, and the graph's input and output
    /// names and shapes against the card's case, nv, N and H. On the native
    /// path every node is checked too: an op or attribute it does not
    /// evaluate is a `Model` error naming it.
    pub fn load(options: &OperatorOptions) -> Result<Operator> {
        let path = options.model.clone();
        if options.threads == 0 {
            return Err(NopError::config("threads", 0, "an integer ≥ 1"));
        }
        let card = ModelCard::for_model(&path)?;
        let engine = match options.inference.unwrap_or(card.inference) {
            Inference::OnnxRuntime => Engine::Ort(Box::new(Self::session(options, &path)?)),
            Inference::Native => {
                let model = onnx::Model::load(&path)?;
                let graph = Self::compile(&model, &card, &path, 1)?;
                Engine::Native { graph: Box::new(graph), model: Box::new(model), fleet: None }
            }
        };
        let mut op = Operator {
            engine,
            path: path.clone(),
            threads: options.threads,
            measurement: vec![],
            history: vec![],
            extra: vec![],
            rows_staging: Default::default(),
            card,
        };
        // The graph's shapes confirm the card's sizes before buffers are sized from them.
        if let Engine::Ort(_) = op.engine {
            op.check_graph()?;
        }
        let c = &op.card;
        op.measurement = vec![0.0; c.state_dim];
        op.history = vec![0.0; c.delay_steps * c.input_dim];
        op.extra = vec![0.0; c.extra_len()];
        Ok(op)
    }

    /// The native graph of `card`'s contract for `batch` rows.
    fn compile(model: &onnx::Model, card: &ModelCard, path: &Path, batch: usize) -> Result<NativeGraph> {
        let io = card.io();
        let concrete = |dims: &[i64]| -> Vec<usize> { dims.iter().map(|&d| if d < 0 { batch } else { d as usize }).collect() };
        let inputs: Vec<(&str, Vec<usize>)> = io.inputs.iter().map(|(name, dims)| (*name, concrete(dims))).collect();
        NativeGraph::compile(model, path, &inputs, (io.output.0, concrete(&io.output.1)))
    }

    fn session(options: &OperatorOptions, path: &Path) -> Result<Session> {
        let environment = runtime::environment(options.library.as_deref())?;
        let fail = |e: ort::Error<_>| NopError::model(path, format!("ONNX Runtime: {e}"));
        let mut builder = Session::builder(&environment).map_err(|e| NopError::model(path, format!("ONNX Runtime: {e}")))?;
        builder = builder.with_optimization_level(GraphOptimizationLevel::All).map_err(fail)?;
        builder = builder.with_intra_threads(options.threads).map_err(fail)?;
        builder = builder.with_inter_threads(1).map_err(fail)?;
        // A spinning pool would burn the core the loop itself needs between calls.
        builder = builder.with_intra_op_spinning(false).map_err(fail)?;
        builder.commit_from_file(path).map_err(|e| NopError::model(path, format!("ONNX Runtime cannot load it: {e}")))
    }

    fn check_graph(&self) -> Result<()> {
        let Engine::Ort(session) = &self.engine else { return Ok(()) };
        let c = &self.card;
        let io = c.io();
        let check = |kind: &str, outlets: &[ort::value::Outlet], name: &str, want: &[i64]| -> Result<()> {
            let outlet = outlets.iter().find(|o| o.name() == name).ok_or_else(|| {
                let names: Vec<&str> = outlets.iter().map(|o| o.name()).collect();
                NopError::model(&self.path, format!("the graph has no {kind} '{name}' (it has {names:?}); the card says case {}", c.case))
            })?;
            let shape: Vec<i64> = outlet.dtype().tensor_shape().map(|s| s.iter().copied().collect()).unwrap_or_default();
            let fits = shape.len() == want.len() && shape.iter().zip(want).all(|(&got, &w)| w < 0 || got == w);
            if !fits {
                return Err(NopError::model(
                    &self.path,
                    format!("{kind} '{name}' has shape {shape:?}, the card implies {want:?} (-1: batch)"),
                ));
            }
            Ok(())
        };
        for (name, want) in &io.inputs {
            check("input", session.inputs(), name, want)?;
        }
        if session.inputs().len() != io.inputs.len() {
            return Err(NopError::model(
                &self.path,
                format!("the graph has {} inputs, a case-{} model has {}", session.inputs().len(), c.case, io.inputs.len()),
            ));
        }
        check("output", session.outputs(), io.output.0, &io.output.1)
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Intra-op threads of the session (ONNX Runtime's; the native path runs on the caller's thread).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The inference path that runs the graph.
    pub fn inference(&self) -> Inference {
        match self.engine {
            Engine::Ort(_) => Inference::OnnxRuntime,
            Engine::Native { .. } => Inference::Native,
        }
    }

    /// How the operator runs, for notes: "ONNX Runtime, 1 thread" or "native".
    pub fn describe_engine(&self) -> String {
        match self.engine {
            Engine::Ort(_) => format!("ONNX Runtime, {} thread(s)", self.threads),
            Engine::Native { .. } => "native inference".to_string(),
        }
    }

    fn stage(&mut self, measurement: &[f64], history: &mut dyn FnMut(&mut [f32])) -> Result<()> {
        crate::error::check_len("measurement", measurement.len(), self.measurement.len())?;
        for (d, s) in self.measurement.iter_mut().zip(measurement) {
            *d = *s as f32;
        }
        history(&mut self.history);
        Ok(())
    }

    fn run(&mut self, out: &mut [f64]) -> Result<()> {
        let Operator { engine, card, path, measurement, history, extra, .. } = self;
        match engine {
            Engine::Ort(session) => run_session(session, card, path, 1, measurement, history, extra, out),
            Engine::Native { graph, .. } => run_native(graph, card, path, 1, measurement, history, extra, out),
        }
    }

    /// P̂ (case 2): `prediction` (2nv) from `measurement` (2nv) and the N
    /// inputs (N·nv, oldest first) written by `history` into its buffer.
    /// A delay-input P̂ needs [`predict_with_delay`](Operator::predict_with_delay).
    pub fn predict(&mut self, measurement: &[f64], history: &mut dyn FnMut(&mut [f32]), prediction: &mut [f64]) -> Result<()> {
        if self.card.takes_delay() {
            return Err(NopError::model(&self.path, "predict() of a delay-input P̂: it needs the delay (use predict_with_delay())"));
        }
        self.predict_inner(measurement, history, prediction)
    }

    /// A delay-input P̂: `prediction` (2nv) of X(T_i + `delay`) from
    /// `measurement`, the N_max padded rows written by `history` and the
    /// horizon `delay`, s.
    pub fn predict_with_delay(
        &mut self,
        measurement: &[f64],
        history: &mut dyn FnMut(&mut [f32]),
        delay: f64,
        prediction: &mut [f64],
    ) -> Result<()> {
        if !self.card.takes_delay() {
            return Err(NopError::model(&self.path, "predict_with_delay() needs a delay-input P̂ (card field 'delay_input')"));
        }
        if !(delay.is_finite() && delay >= 0.0 && delay <= self.card.delay_steps as f64 * self.card.dt * (1.0 + 1e-9)) {
            return Err(NopError::input(
                "delay",
                format!(
                    "{delay} s; expected a horizon in [0, {} s] (N_max = {} steps)",
                    self.card.delay_steps as f64 * self.card.dt,
                    self.card.delay_steps
                ),
            ));
        }
        self.extra[0] = delay as f32;
        self.predict_inner(measurement, history, prediction)
    }

    fn predict_inner(&mut self, measurement: &[f64], history: &mut dyn FnMut(&mut [f32]), prediction: &mut [f64]) -> Result<()> {
        if self.card.case != 2 || self.card.is_residual() {
            let what = if self.card.is_residual() { "a residual operator (use correct())" } else { "case 1" };
            return Err(NopError::model(&self.path, format!("predict() needs a case-2 model (P̂); this is {what}")));
        }
        crate::error::check_len("prediction", prediction.len(), self.card.state_dim)?;
        self.stage(measurement, history)?;
        self.run(prediction)
    }

    /// A residual operator: `correction` (n, 2nv for a robot) to the coarse numerical
    /// predictor's `coarse` P(0) (2nv), from `measurement` (2nv) and the N
    /// inputs written by `history`. The prediction is `coarse + correction`.
    pub fn correct(
        &mut self,
        measurement: &[f64],
        history: &mut dyn FnMut(&mut [f32]),
        coarse: &[f64],
        correction: &mut [f64],
    ) -> Result<()> {
        if !self.card.is_residual() {
            return Err(NopError::model(
                &self.path,
                format!("correct() needs a residual operator; this is a case-{} model", self.card.case),
            ));
        }
        crate::error::check_len("coarse_prediction", coarse.len(), self.extra.len())?;
        crate::error::check_len("correction", correction.len(), self.card.state_dim)?;
        for (d, s) in self.extra.iter_mut().zip(coarse) {
            *d = *s as f32;
        }
        self.stage(measurement, history)?;
        self.run(correction)
    }

    /// M̂ (case 1): `horizon` ((H+1)·2nv) from `measurement`, the inputs and
    /// `reference` ((H+1)·3nv rows [q_d, q̇_d, q̈_d] at T_i + D + s·dt).
    pub fn trajectory(
        &mut self,
        measurement: &[f64],
        history: &mut dyn FnMut(&mut [f32]),
        reference: &[f64],
        horizon: &mut [f64],
    ) -> Result<()> {
        if self.card.case != 1 {
            return Err(NopError::model(&self.path, "trajectory() needs a case-1 model (M̂); this is case 2"));
        }
        crate::error::check_len("reference", reference.len(), self.extra.len())?;
        crate::error::check_len("horizon", horizon.len(), self.card.horizon_points * 2 * self.card.nv)?;
        for (d, s) in self.extra.iter_mut().zip(reference) {
            *d = *s as f32;
        }
        self.stage(measurement, history)?;
        self.run(horizon)
    }

    /// A batch of `rows` evaluations in one session run (for evaluating
    /// datasets): `measurement` (rows·2nv), `history` (rows·N·nv), `extra`:
    /// the reference (rows·(H+1)·3nv) for case 1, the coarse prediction
    /// (rows·2nv) for a residual operator, else empty; returns rows·2nv
    /// (case 2, residual) or rows·(H+1)·2nv (case 1) values, row-major.
    pub fn evaluate_batch(&mut self, rows: usize, measurement: &[f64], history: &[f64], extra: &[f64]) -> Result<Vec<f64>> {
        let c = &self.card;
        crate::error::check_len("measurement", measurement.len(), rows * c.state_dim)?;
        crate::error::check_len("input_history", history.len(), rows * c.delay_steps * c.input_dim)?;
        crate::error::check_len(c.extra_name().unwrap_or("reference"), extra.len(), rows * c.extra_len())?;
        let out_len = if c.case == 1 { c.horizon_points * 2 * c.nv } else { c.state_dim };
        let f32s = |x: &[f64]| x.iter().map(|&v| v as f32).collect::<Vec<f32>>();
        let mut out = vec![0.0; rows * out_len];
        if rows == 0 {
            return Ok(out);
        }
        let (m, h, e) = (f32s(measurement), f32s(history), f32s(extra));
        match &mut self.engine {
            Engine::Ort(session) => run_session(session, &self.card, &self.path, rows, &m, &h, &e, &mut out)?,
            Engine::Native { model, .. } => {
                // One graph for chunks of up to NATIVE_BATCH rows (and one for the last, shorter chunk).
                let (w, hist, ex) = (c.state_dim, c.delay_steps * c.input_dim, c.extra_len());
                let mut graph: Option<NativeGraph> = None;
                let mut start = 0;
                while start < rows {
                    let n = NATIVE_BATCH.min(rows - start);
                    if graph.as_ref().is_none_or(|g| g.batch() != n) {
                        graph = Some(Self::compile(model, &self.card, &self.path, n)?);
                    }
                    let g = graph.as_mut().ok_or_else(|| NopError::model(&self.path, "no native graph"))?;
                    run_native(
                        g,
                        &self.card,
                        &self.path,
                        n,
                        &m[start * w..(start + n) * w],
                        &h[start * hist..(start + n) * hist],
                        &e[start * ex..(start + n) * ex],
                        &mut out[start * out_len..(start + n) * out_len],
                    )?;
                    start += n;
                }
            }
        }
        Ok(out)
    }

    /// A fleet's evaluations in one call (the arms of a vector env): `rows` (≤ [`MAX_FLEET`])
    /// rows of inputs laid out as [`evaluate_batch`](Operator::evaluate_batch)'s into `out`
    /// (rows × the output's length). After a first call of `rows` rows, another of as many
    /// allocates nothing on the native path (its staging and the graph of that batch size are
    /// kept; another row count compiles the graph again); ONNX Runtime allocates its output.
    pub fn evaluate_rows(&mut self, rows: usize, measurement: &[f64], history: &[f64], extra: &[f64], out: &mut [f64]) -> Result<()> {
        if rows > MAX_FLEET {
            return Err(NopError::config("rows", rows, format!("at most {MAX_FLEET} rows per call")));
        }
        let c = &self.card;
        crate::error::check_len("measurement", measurement.len(), rows * c.state_dim)?;
        crate::error::check_len("input_history", history.len(), rows * c.delay_steps * c.input_dim)?;
        crate::error::check_len(c.extra_name().unwrap_or("reference"), extra.len(), rows * c.extra_len())?;
        let out_len = if c.case == 1 { c.horizon_points * 2 * c.nv } else { c.state_dim };
        crate::error::check_len(c.output_name(), out.len(), rows * out_len)?;
        if rows == 0 {
            return Ok(());
        }
        for (buf, src) in self.rows_staging.iter_mut().zip([measurement, history, extra]) {
            if buf.len() != src.len() {
                buf.resize(src.len(), 0.0);
            }
            for (d, s) in buf.iter_mut().zip(src) {
                *d = *s as f32;
            }
        }
        let [m, h, e] = &self.rows_staging;
        match &mut self.engine {
            Engine::Ort(session) => run_session(session, &self.card, &self.path, rows, m, h, e, out),
            Engine::Native { model, fleet, .. } => {
                if fleet.as_ref().is_none_or(|g| g.batch() != rows) {
                    *fleet = Some(Box::new(Self::compile(model, &self.card, &self.path, rows)?));
                }
                let g = fleet.as_mut().ok_or_else(|| NopError::model(&self.path, "no native graph"))?;
                run_native(g, &self.card, &self.path, rows, m, h, e, out)
            }
        }
    }

    /// Raw evaluation on caller arrays (for parity tests and benchmarks):
    /// `measurement` (2nv), `history` (N·nv), `extra` (the reference
    /// ((H+1)·3nv) for case 1, the coarse prediction (2nv) for a residual
    /// operator, else empty) into `out` (2nv or (H+1)·2nv).
    pub fn evaluate(&mut self, measurement: &[f64], history: &[f64], extra: &[f64], out: &mut [f64]) -> Result<()> {
        crate::error::check_len("input_history", history.len(), self.history.len())?;
        let mut copy = |buf: &mut [f32]| {
            for (d, s) in buf.iter_mut().zip(history) {
                *d = *s as f32;
            }
        };
        if self.card.case == 1 {
            self.trajectory(measurement, &mut copy, extra, out)
        } else if self.card.is_residual() {
            self.correct(measurement, &mut copy, extra, out)
        } else if self.card.takes_delay() {
            crate::error::check_len("delay", extra.len(), 1)?;
            self.predict_with_delay(measurement, &mut copy, extra[0], out)
        } else {
            self.predict(measurement, &mut copy, out)
        }
    }
}

/// Rows per native graph in [`Operator::evaluate_batch`].
pub const NATIVE_BATCH: usize = 64;

/// Most rows of one [`Operator::evaluate_rows`] call (a fleet's arms; its native graph's
/// buffers grow with them).
pub const MAX_FLEET: usize = 4096;

/// One native run on a batch of `rows`, outputs converted into `out` (checked finite).
#[allow(clippy::too_many_arguments)] // as run_session
fn run_native(
    graph: &mut NativeGraph,
    c: &ModelCard,
    path: &Path,
    rows: usize,
    measurement: &[f32],
    history: &[f32],
    extra: &[f32],
    out: &mut [f64],
) -> Result<()> {
    let all: [&[f32]; 3] = [measurement, history, extra];
    let inputs = if c.extra_name().is_some() { &all[..] } else { &all[..2] };
    let values = graph.run(inputs)?;
    let name = c.output_name();
    crate::error::check_len(name, values.len(), out.len())?;
    for (d, s) in out.iter_mut().zip(values) {
        *d = f64::from(*s);
    }
    check_finite(out, name, path, rows)
}

fn check_finite(out: &[f64], name: &str, path: &Path, rows: usize) -> Result<()> {
    if let Some(i) = out.iter().position(|v| !v.is_finite()) {
        let row = i / (out.len() / rows);
        return Err(NopError::input(
            format!("{} of {}", name, path.display()),
            format!("output component {i} (row {row}) is {}: the inputs are outside what the float32 operator can represent", out[i]),
        ));
    }
    Ok(())
}

/// One session run on a batch of `rows`, outputs converted into `out`
/// (checked finite: the network runs in float32).
#[allow(clippy::too_many_arguments)] // the session's parts, borrowed separately
fn run_session(
    session: &mut Session,
    c: &ModelCard,
    path: &Path,
    rows: usize,
    measurement: &[f32],
    history: &[f32],
    extra: &[f32],
    out: &mut [f64],
) -> Result<()> {
    let (w, n, big_n) = (c.state_dim, c.input_dim, c.delay_steps);
    let fail = |e: ort::Error| NopError::model(path, format!("ONNX Runtime run failed: {e}"));
    let m = TensorRef::from_array_view(([rows, w], measurement)).map_err(fail)?;
    let h = TensorRef::from_array_view(([rows, big_n, n], history)).map_err(fail)?;
    let (name, outputs) = if c.case == 1 {
        let r = TensorRef::from_array_view(([rows, c.horizon_points, 3 * n], extra)).map_err(fail)?;
        ("horizon", session.run(ort::inputs!["measurement" => m, "input_history" => h, "reference" => r]).map_err(fail)?)
    } else if c.is_residual() {
        let p = TensorRef::from_array_view(([rows, w], extra)).map_err(fail)?;
        ("correction", session.run(ort::inputs!["measurement" => m, "input_history" => h, "coarse_prediction" => p]).map_err(fail)?)
    } else if c.takes_delay() {
        let d = TensorRef::from_array_view(([rows, 1], extra)).map_err(fail)?;
        ("prediction", session.run(ort::inputs!["measurement" => m, "input_history" => h, "delay" => d]).map_err(fail)?)
    } else {
        ("prediction", session.run(ort::inputs!["measurement" => m, "input_history" => h]).map_err(fail)?)
    };
    let (_, values) = outputs[name].try_extract_tensor::<f32>().map_err(fail)?;
    crate::error::check_len(name, values.len(), out.len())?;
    for (d, s) in out.iter_mut().zip(values) {
        *d = f64::from(*s);
    }
    check_finite(out, name, path, rows)
}
