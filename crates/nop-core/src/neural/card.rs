//! Model cards: the JSON written next to every exported operator
//! (`nop.operators.export`, format `nop-model-card/1`). The loop trusts a model only
//! after its card matches the simulation it is asked to serve.

use std::path::{Path, PathBuf};

use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::error::{NopError, Result};
use crate::robot::model::Model;
use crate::sim::config::SimConfig;
use crate::sim::delay::DelayVariation;

/// The card format this build reads.
pub const CARD_FORMAT: &str = "nop-model-card/1";

/// The card's seal: sha256 (hex) of its canonical JSON without this field
/// ([`card_digest`]), added by [`ModelCard::write`] and [`ModelCard::reseal`];
/// [`ModelCard::parse`] refuses a card without it or whose contents no longer
/// match it, so a bit flip or an edit never loads as another valid card.
pub const CARD_SEAL: &str = "card_sha256";

/// Canonical JSON of a value, the one form the card's seal is computed over:
/// every object's keys sorted (by their UTF-8 bytes), no whitespace, strings
/// UTF-8 with JSON's escapes, numbers as serde_json writes them (integers as
/// written, floats in their shortest round-trip form). Whitespace, key order
/// and string escapes of the file therefore do not change it; a value does.
pub fn canonical_json(v: &Value) -> String {
    fn sorted(v: &Value) -> Value {
        match v {
            Value::Object(map) => {
                let mut entries: Vec<(&String, &Value)> = map.iter().collect();
                entries.sort_by(|a, b| a.0.cmp(b.0));
                Value::Object(entries.into_iter().map(|(k, v)| (k.clone(), sorted(v))).collect())
            }
            Value::Array(list) => Value::Array(list.iter().map(sorted).collect()),
            other => other.clone(),
        }
    }
    // A Value always serialises (its keys are strings).
    serde_json::to_string(&sorted(v)).unwrap_or_default()
}

/// The seal of a card's JSON: sha256 (hex) of [`canonical_json`] of the card
/// without its [`CARD_SEAL`] field.
pub fn card_digest(v: &Value) -> String {
    let mut rest = v.clone();
    if let Value::Object(map) = &mut rest {
        map.shift_remove(CARD_SEAL);
    }
    hex(&Sha256::digest(canonical_json(&rest).as_bytes()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The text of a card with its seal set to [`card_digest`] (any previous seal
/// replaced, the other fields kept in their order): pretty JSON and a newline.
fn sealed_text(mut v: serde_json::Map<String, Value>, path: &Path) -> Result<String> {
    v.shift_remove(CARD_SEAL);
    let digest = card_digest(&Value::Object(v.clone()));
    v.insert(CARD_SEAL.into(), Value::from(digest));
    Ok(serde_json::to_string_pretty(&Value::Object(v)).map_err(|e| NopError::model(path, e.to_string()))? + "\n")
}

/// A card's JSON text with its seal set to the digest of its contents (any
/// previous seal replaced; `path` names it in errors): pretty JSON, the fields
/// in their order. Only the JSON is checked here; [`ModelCard::reseal`]
/// checks the fields too before it writes.
pub fn seal_text(body: &str, path: &Path) -> Result<String> {
    match serde_json::from_str(body) {
        Ok(Value::Object(map)) => sealed_text(map, path),
        Ok(_) => Err(NopError::model(path, "the card is not a JSON object")),
        Err(e) => Err(NopError::model(path, format!("the card is not valid JSON: {e}"))),
    }
}

/// How to re-seal a card edited on purpose (named in the refusals).
const RESEAL_HINT: &str = "if you edited it on purpose, check it and re-seal it with `nop card reseal PATH` (Python: nop.operators.export.reseal_card(PATH)); otherwise export the model again";

/// Refuse a card whose seal is missing or does not match its contents.
fn check_seal(v: &Value, path: &Path) -> Result<()> {
    let want = card_digest(v);
    match v.get(CARD_SEAL) {
        None => Err(NopError::model(
            path,
            format!(
                "the card has no '{CARD_SEAL}' (the seal nop writes over its contents): it was written by an older nop, by hand, or its seal field was damaged, and nothing shows it is the card that was exported; {RESEAL_HINT}"
            ),
        )),
        Some(Value::String(got)) if *got == want => Ok(()),
        Some(got) => Err(NopError::model(
            path,
            format!(
                "card field '{CARD_SEAL}' is {got}, but the card's contents have sha256 {want}: the card was edited or damaged after it was written; {RESEAL_HINT}"
            ),
        )),
    }
}

/// What the loop needs from a model card.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelCard {
    /// The card file.
    pub path: PathBuf,
    /// Model name.
    pub name: String,
    /// 1: M̂ (trajectory over the horizon), 2: P̂ (the prediction P(0)).
    pub case: u8,
    /// Step dt the model was trained for, s.
    pub dt: f64,
    /// Delay D, s.
    pub delay: f64,
    /// D / dt: length of the input history.
    pub delay_steps: usize,
    /// Horizon h of case 1, s.
    pub horizon: f64,
    /// h / dt + 1 trajectory points of case 1.
    pub horizon_points: usize,
    /// Robot name (empty on a system's card).
    pub robot: String,
    /// Joints nv (0 on a system's card).
    pub nv: usize,
    /// The [`crate::system::System`] it was trained for, when not a robot
    /// (the card's `system.name`, e.g. "unicycle"); `None` on a robot's card.
    pub system: Option<String>,
    /// State size n of the measurement and prediction (2nv for a robot).
    pub state_dim: usize,
    /// Input size m of the input history (nv for a robot).
    pub input_dim: usize,
    /// State component names of a system's card (empty on a robot's).
    pub state_names: Vec<String>,
    /// Joint names, in the model's order (may be empty on old cards).
    pub joint_names: Vec<String>,
    /// [`Model::dynamics_hash`] of the robot it was trained for (absent on old cards).
    pub dynamics_hash: Option<String>,
    /// The joints locked on the robot it was trained for, by name (card field
    /// `robot.locked_joints`, a mapping name → value; absent: none).
    pub locked_joints: Vec<(String, f64)>,
    /// A residual operator (case 2 only): the RK4 step of the coarse numerical
    /// predictor whose P(0) it corrects, s (card field `residual.coarse_step`).
    /// The model then takes `coarse_prediction` and returns `correction`.
    pub coarse_step: Option<f64>,
    /// The operating envelope it was trained for (absent when the card says nothing).
    pub envelope: Option<Envelope>,
    /// A delay-input operator (case 2, card field `delay_input`): it takes the
    /// prediction horizon as the input `delay` and a history padded to
    /// `delay_steps` = N_max rows (see [`crate::sim::delay`]).
    pub delay_input: Option<DelayInput>,
    /// Which inference path runs the model (card field `inference`; absent:
    /// [`Inference::OnnxRuntime`], what every card meant before the field existed).
    pub inference: Inference,
    /// sha256 of the .onnx file, hex.
    pub onnx_sha256: String,
    /// The whole card as written (training recipe, curves, provenance).
    pub json: Value,
}

/// Which inference path evaluates an operator's ONNX graph: the card's
/// field `inference` ("onnxruntime" or "native"), overridden by the caller's
/// choice ([`crate::neural::OperatorOptions::inference`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Inference {
    /// ONNX Runtime (loaded at run time): the default, and the faster for the
    /// FNOs and for batches.
    #[default]
    OnnxRuntime,
    /// nop's own evaluator of the graph ([`crate::neural::native`]): no fixed
    /// cost per call and no ONNX Runtime needed; for small operators at batch 1.
    Native,
}

impl Inference {
    /// Every path, as the card and the options spell it.
    pub const NAMES: &'static [&'static str] = &["onnxruntime", "native"];

    /// The card's spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Inference::OnnxRuntime => "onnxruntime",
            Inference::Native => "native",
        }
    }

    /// Parse a spelling of [`Inference::NAMES`] (`field` names the option or card field in the error).
    pub fn parse(text: &str, field: &str) -> Result<Inference> {
        match text {
            "onnxruntime" => Ok(Inference::OnnxRuntime),
            "native" => Ok(Inference::Native),
            other => Err(NopError::config_debug(field, other, "\"onnxruntime\" (ONNX Runtime) or \"native\" (nop's own evaluator)")),
        }
    }
}

impl std::fmt::Display for Inference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The card's `inference` field (absent or null: ONNX Runtime).
fn inference(v: &Value, path: &Path) -> Result<Inference> {
    match v.get("inference") {
        None | Some(Value::Null) => Ok(Inference::OnnxRuntime),
        Some(Value::String(s)) => Inference::parse(s, "inference")
            .map_err(|_| NopError::model(path, format!("card field 'inference' is {s:?}, expected one of {:?}", Inference::NAMES))),
        Some(other) => Err(NopError::model(path, format!("card field 'inference' is {other}, expected one of {:?}", Inference::NAMES))),
    }
}

/// What a delay-input operator's card records (field `delay_input`):
/// `{"max_delay_steps": N_max, "variation": {...}, "padding": "..."}`.
#[derive(Clone, Debug, PartialEq)]
pub struct DelayInput {
    /// N_max: rows of the padded input history (equals the card's `delay_steps`).
    pub max_delay_steps: usize,
    /// The delay variation of its training data (around the card's `delay`, D_0).
    pub variation: DelayVariation,
}

/// The padding convention a delay-input card states (the one [`crate::sim::delay::pad_history`] implements).
pub const DELAY_PADDING: &str = "the L = delay/dt inputs of the delay line oldest first, then the newest of them repeated to N_max rows";

/// `delay_input` of a card (absent: a fixed-delay operator): a case-2 P̂ of a
/// robot, N_max equal to `delay_steps`, the variation valid for the card's D_0 and dt.
fn delay_input(v: &Value, path: &Path, case: u8) -> Result<Option<DelayInput>> {
    if v.get("delay_input").is_none_or(Value::is_null) {
        return Ok(None);
    }
    if case != 2 || v.get("residual").is_some_and(|r| !r.is_null()) || v.get("system").is_some() {
        return Err(NopError::model(
            path,
            "card field 'delay_input' on a card that is not a robot's case-2 P̂ (the one operator that takes the delay)",
        ));
    }
    let max_delay_steps = count(v, path, "delay_input.max_delay_steps")?;
    if max_delay_steps != count(v, path, "delay_steps")? {
        return Err(NopError::model(
            path,
            format!("card field 'delay_input.max_delay_steps' is {max_delay_steps}, expected delay_steps (the padded history's rows)"),
        ));
    }
    let variation: DelayVariation = serde_json::from_value(field(v, path, "delay_input.variation")?.clone())
        .map_err(|e| NopError::model(path, format!("card field 'delay_input.variation' is not a delay variation: {e}")))?;
    let (d0, dt) = (number(v, path, "delay")?, number(v, path, "dt")?);
    variation.validate(d0, dt).map_err(|e| NopError::model(path, format!("card field 'delay_input.variation': {e}")))?;
    Ok(Some(DelayInput { max_delay_steps, variation }))
}

/// The references an operator was trained for: the paper's sinusoid
/// `q_0 + A sin(ω t + φ_j)` with A and ω in these closed ranges. The card's
/// `envelope` field `{"amplitude": [lo, hi], "frequency": [lo, hi]}` (rad,
/// rad/s; written by `training/train_fno.py` from the data's rollout
/// options) or, on cards without it, the ranges its dataset recorded
/// (`dataset.options.amplitude_range`/`frequency_range`: the paper's models
/// give A = 0.2 rad, ω = 0.6 rad/s).
#[derive(Clone, Debug, PartialEq)]
pub struct Envelope {
    /// Reference amplitudes A, rad.
    pub amplitude: [f64; 2],
    /// Reference angular frequencies ω, rad/s.
    pub frequency: [f64; 2],
}

impl Envelope {
    /// Whether a sinusoid of amplitude `a` and frequency `w` is inside (with a
    /// relative slack of 1e-9 for ranges written through JSON).
    pub fn contains(&self, a: f64, w: f64) -> bool {
        let within = |x: f64, [lo, hi]: [f64; 2]| {
            let slack = 1e-9 * lo.abs().max(hi.abs()).max(1.0);
            x >= lo - slack && x <= hi + slack
        };
        within(a, self.amplitude) && within(w, self.frequency)
    }

    /// As the card's `envelope` field.
    pub fn to_json(&self) -> Value {
        serde_json::json!({"amplitude": self.amplitude, "frequency": self.frequency})
    }
}

/// A `[lo, hi]` range of finite numbers with lo ≤ hi at `name`.
fn range(v: &Value, path: &Path, name: &str) -> Result<[f64; 2]> {
    let bad = || NopError::model(path, format!("card field '{name}' is not a range [lo, hi] of finite numbers with lo ≤ hi"));
    let list = field(v, path, name)?.as_array().ok_or_else(bad)?;
    match list.iter().map(|x| x.as_f64().filter(|x| x.is_finite())).collect::<Option<Vec<f64>>>() {
        Some(r) if r.len() == 2 && r[0] <= r[1] => Ok([r[0], r[1]]),
        _ => Err(bad()),
    }
}

/// The card's envelope: its `envelope` field, else its dataset's rollout ranges, else none.
fn envelope(v: &Value, path: &Path) -> Result<Option<Envelope>> {
    if v.get("envelope").is_some_and(|e| !e.is_null()) {
        return Ok(Some(Envelope { amplitude: range(v, path, "envelope.amplitude")?, frequency: range(v, path, "envelope.frequency")? }));
    }
    let options = v.get("dataset").and_then(|d| d.get("options"));
    match options {
        Some(o) if o.get("amplitude_range").is_some() && o.get("frequency_range").is_some() => Ok(Some(Envelope {
            amplitude: range(v, path, "dataset.options.amplitude_range")?,
            frequency: range(v, path, "dataset.options.frequency_range")?,
        })),
        _ => Ok(None),
    }
}

/// The I/O contract of an exported operator: input names and shapes in
/// order, then the output's; `-1` is the batch axis.
///
/// A residual operator (case 2 with a coarse base predictor) takes the base's
/// prediction as a third input, `coarse_prediction` (-1, 2nv), and returns
/// `correction` (-1, 2nv): the predictor adds it to the base's float64
/// prediction, so the network's float32 rounding touches only the small
/// correction.
#[derive(Clone, Debug, PartialEq)]
pub struct IoContract {
    /// `measurement` (-1, 2nv), `input_history` (-1, N, nv) and, for case 1, `reference` (-1, H+1, 3nv).
    pub inputs: Vec<(&'static str, Vec<i64>)>,
    /// `prediction` (-1, 2nv) for case 2, `horizon` (-1, H+1, 2nv) for case 1,
    /// `correction` (-1, 2nv) for a residual operator.
    pub output: (&'static str, Vec<i64>),
}

impl IoContract {
    /// The contract of a case-`case` model for `nv` joints, `delay_steps` N
    /// and `horizon_points` H + 1 (case 1 only).
    pub fn new(case: u8, nv: usize, delay_steps: usize, horizon_points: usize) -> IoContract {
        IoContract::for_sizes(case, 2 * nv, nv, delay_steps, horizon_points)
    }

    /// The contract for states of `state_dim` and inputs of `input_dim`
    /// components (a [`crate::system::System`]'s; a robot's are 2nv and nv;
    /// case 1's reference is 3 × the input size, a robot's [q_d, q̇_d, q̈_d]).
    pub fn for_sizes(case: u8, state_dim: usize, input_dim: usize, delay_steps: usize, horizon_points: usize) -> IoContract {
        let (w, n, h) = (state_dim as i64, input_dim as i64, horizon_points as i64);
        let mut inputs = vec![("measurement", vec![-1, w]), ("input_history", vec![-1, delay_steps as i64, n])];
        let output = if case == 1 {
            inputs.push(("reference", vec![-1, h, 3 * n]));
            ("horizon", vec![-1, h, w])
        } else {
            ("prediction", vec![-1, w])
        };
        IoContract { inputs, output }
    }

    /// This contract with the prediction horizon as one more input, `delay`
    /// (-1, 1), s: a delay-input P̂, whose `input_history` has N_max rows.
    pub fn with_delay(mut self) -> IoContract {
        self.inputs.push(("delay", vec![-1, 1]));
        self
    }

    /// The contract of a residual operator (case 2) for `nv` joints and `delay_steps` N.
    pub fn residual(nv: usize, delay_steps: usize) -> IoContract {
        let mut io = IoContract::new(2, nv, delay_steps, 0);
        io.inputs.push(("coarse_prediction", vec![-1, 2 * nv as i64]));
        io.output = ("correction", vec![-1, 2 * nv as i64]);
        io
    }

    /// As the card's `io` field: `{name: ["batch", d1, ...]}`.
    pub fn to_json(&self) -> Value {
        let shape = |dims: &[i64]| Value::Array(dims.iter().map(|&d| if d < 0 { Value::from("batch") } else { Value::from(d) }).collect());
        let mut map = serde_json::Map::new();
        for (name, dims) in self.inputs.iter().chain(std::iter::once(&self.output)) {
            map.insert(name.to_string(), shape(dims));
        }
        Value::Object(map)
    }
}

fn field<'a>(v: &'a Value, path: &Path, name: &str) -> Result<&'a Value> {
    let mut cur = v;
    for part in name.split('.') {
        cur = cur.get(part).ok_or_else(|| NopError::model(path, format!("the card has no field '{name}'")))?;
    }
    Ok(cur)
}

fn number(v: &Value, path: &Path, name: &str) -> Result<f64> {
    field(v, path, name)?
        .as_f64()
        .filter(|x| x.is_finite())
        .ok_or_else(|| NopError::model(path, format!("card field '{name}' is not a finite number")))
}

fn count(v: &Value, path: &Path, name: &str) -> Result<usize> {
    field(v, path, name)?
        .as_u64()
        .map(|x| x as usize)
        .ok_or_else(|| NopError::model(path, format!("card field '{name}' is not a whole number")))
}

fn text(v: &Value, path: &Path, name: &str) -> Result<String> {
    field(v, path, name)?.as_str().map(str::to_string).ok_or_else(|| NopError::model(path, format!("card field '{name}' is not a string")))
}

/// `residual.coarse_step` of a card (absent: not a residual operator): a
/// positive whole multiple of the card's dt, on a case-2 card only.
fn residual_step(v: &Value, path: &Path, case: u8) -> Result<Option<f64>> {
    match v.get("residual") {
        None | Some(Value::Null) => Ok(None),
        Some(_) => {
            if case != 2 {
                return Err(NopError::model(
                    path,
                    format!("card field 'residual' on a case-{case} card: residual operators predict P(0), case 2"),
                ));
            }
            let h = number(v, path, "residual.coarse_step")?;
            let dt = number(v, path, "dt")?;
            let k = (h / dt).round();
            if !(k >= 1.0 && (h - k * dt).abs() <= 1e-9 * h.max(dt)) {
                return Err(NopError::model(
                    path,
                    format!("card field 'residual.coarse_step' is {h}, expected a whole multiple ≥ 1 of dt = {dt} s"),
                ));
            }
            Ok(Some(h))
        }
    }
}

/// The card's path for a model file: `model.onnx` → `model.json`.
pub fn card_path(onnx: &Path) -> PathBuf {
    onnx.with_extension("json")
}

/// sha256 of a file, hex.
pub fn sha256_file(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| NopError::io(path, e.to_string()))?;
    Ok(hex(&Sha256::digest(&bytes)))
}

/// Most joints a model card may describe.
pub const MAX_CARD_NV: usize = 1_000;

impl ModelCard {
    /// Read and check a card file.
    pub fn load(path: &Path) -> Result<ModelCard> {
        let body = std::fs::read_to_string(path).map_err(|e| NopError::io(path, format!("cannot read the model card: {e}")))?;
        ModelCard::parse(&body, path)
    }

    /// The card of the model file `onnx` (the .json beside it), checked
    /// against the file's sha256: a model and a card from different exports
    /// are refused.
    pub fn for_model(onnx: &Path) -> Result<ModelCard> {
        if !onnx.is_file() {
            return Err(NopError::io(onnx, "no such model file"));
        }
        let card_file = card_path(onnx);
        if !card_file.is_file() {
            return Err(NopError::model(
                onnx,
                format!("its model card {} is missing; every model needs the card written by nop.operators.export", card_file.display()),
            ));
        }
        let card = ModelCard::load(&card_file)?;
        let digest = sha256_file(onnx)?;
        if digest != card.onnx_sha256 {
            return Err(NopError::model(
                onnx,
                format!(
                    "sha256 {digest} does not match the card {} (onnx_sha256 {}): the model and its card belong to different exports",
                    card_file.display(),
                    card.onnx_sha256
                ),
            ));
        }
        Ok(card)
    }

    /// Re-seal the card file `path` (a model's `.onnx` names its card): its
    /// [`CARD_SEAL`] set to the digest of its contents as they are now, for a
    /// card edited on purpose or written before cards were sealed. The fields
    /// are checked as [`ModelCard::parse`] reads them before the card is
    /// written again, atomically (pretty JSON, fields in their order).
    pub fn reseal(path: &Path) -> Result<ModelCard> {
        let path = if path.extension().is_some_and(|e| e == "onnx") { card_path(path) } else { path.to_path_buf() };
        let body = std::fs::read_to_string(&path).map_err(|e| NopError::io(&path, format!("cannot read the model card: {e}")))?;
        let text = seal_text(&body, &path)?;
        let card = ModelCard::parse(&text, &path)?;
        crate::io::write_atomic(&path, text.as_bytes())?;
        Ok(card)
    }

    /// Parse a card's JSON text (`path` names it in errors): its seal
    /// ([`CARD_SEAL`]) first, then its fields.
    pub fn parse(body: &str, path: &Path) -> Result<ModelCard> {
        let v: Value = serde_json::from_str(body).map_err(|e| NopError::model(path, format!("the card is not valid JSON: {e}")))?;
        if !v.is_object() {
            return Err(NopError::model(path, "the card is not a JSON object"));
        }
        check_seal(&v, path)?;
        let format = text(&v, path, "format")?;
        if format != CARD_FORMAT {
            return Err(NopError::model(path, format!("card format is '{format}', expected '{CARD_FORMAT}'")));
        }
        let case = count(&v, path, "case")?;
        if case != 1 && case != 2 {
            return Err(NopError::model(path, format!("card field 'case' is {case}, expected 1 or 2")));
        }
        // A system's card (`system` {name, state_dim, input_dim, state_names}) or a robot's (`robot`).
        let is_system = v.get("system").is_some();
        if is_system && case != 2 {
            return Err(NopError::model(path, format!("a system's card has case {case}; systems have case-2 models only")));
        }
        // Sizes the session's buffers are allocated from: bounded before use.
        use crate::limits;
        let sizes: &[(&str, usize)] = if is_system {
            &[("system.state_dim", 2 * MAX_CARD_NV), ("system.input_dim", MAX_CARD_NV)]
        } else {
            &[("robot.nv", MAX_CARD_NV)]
        };
        for &(field, max) in
            [("delay_steps", limits::MAX_DELAY_STEPS), ("horizon_points", limits::MAX_HORIZON_STEPS + 1)].iter().chain(sizes)
        {
            let value = count(&v, path, field)?;
            if value > max {
                return Err(NopError::model(path, format!("card field '{field}' is {value}, beyond the limit {max}")));
            }
        }
        let joint_names = match v.get("robot").and_then(|r| r.get("joint_names")).and_then(Value::as_array) {
            Some(list) => list.iter().map(|j| j.as_str().unwrap_or("").to_string()).collect(),
            None => Vec::new(),
        };
        let dynamics_hash = match v.get("robot").and_then(|r| r.get("dynamics_hash")) {
            None | Some(Value::Null) => None,
            Some(_) => Some(text(&v, path, "robot.dynamics_hash")?),
        };
        let locked_joints = match v.get("robot").and_then(|r| r.get("locked_joints")) {
            None | Some(Value::Null) => Vec::new(),
            Some(Value::Object(map)) => {
                let mut out = Vec::new();
                for (name, value) in map {
                    let x = value.as_f64().ok_or_else(|| {
                        NopError::model(path, format!("card field 'robot.locked_joints.{name}' is {value}, expected a number"))
                    })?;
                    out.push((name.clone(), x));
                }
                out.sort_by(|a, b| a.0.cmp(&b.0));
                out
            }
            Some(other) => {
                return Err(NopError::model(path, format!("card field 'robot.locked_joints' is {other}, expected a mapping name → value")))
            }
        };
        let coarse_step = residual_step(&v, path, case as u8)?;
        let delay_input = delay_input(&v, path, case as u8)?;
        if is_system && coarse_step.is_some() {
            return Err(NopError::model(
                path,
                "card field 'residual' on a system's card: residual operators correct a robot's numerical predictor",
            ));
        }
        Ok(ModelCard {
            path: path.to_path_buf(),
            name: text(&v, path, "name").unwrap_or_default(),
            case: case as u8,
            dt: number(&v, path, "dt")?,
            delay: number(&v, path, "delay")?,
            delay_steps: count(&v, path, "delay_steps")?,
            horizon: number(&v, path, "horizon")?,
            horizon_points: count(&v, path, "horizon_points")?,
            robot: if is_system { String::new() } else { text(&v, path, "robot.name")? },
            nv: if is_system { 0 } else { count(&v, path, "robot.nv")? },
            system: if is_system { Some(text(&v, path, "system.name")?) } else { None },
            state_dim: if is_system { count(&v, path, "system.state_dim")? } else { 2 * count(&v, path, "robot.nv")? },
            input_dim: if is_system { count(&v, path, "system.input_dim")? } else { count(&v, path, "robot.nv")? },
            state_names: match v.get("system").and_then(|r| r.get("state_names")).and_then(Value::as_array) {
                Some(list) => list.iter().map(|j| j.as_str().unwrap_or("").to_string()).collect(),
                None => Vec::new(),
            },
            joint_names,
            dynamics_hash,
            locked_joints,
            coarse_step,
            envelope: envelope(&v, path)?,
            delay_input,
            inference: inference(&v, path)?,
            onnx_sha256: text(&v, path, "onnx_sha256")?,
            json: v,
        })
    }

    /// The I/O contract this card describes.
    pub fn io(&self) -> IoContract {
        if self.coarse_step.is_some() {
            IoContract::residual(self.nv, self.delay_steps)
        } else if self.delay_input.is_some() {
            IoContract::for_sizes(self.case, self.state_dim, self.input_dim, self.delay_steps, self.horizon_points).with_delay()
        } else {
            IoContract::for_sizes(self.case, self.state_dim, self.input_dim, self.delay_steps, self.horizon_points)
        }
    }

    /// The output's name in the I/O contract ([`ModelCard::io`]'s, without building it).
    pub fn output_name(&self) -> &'static str {
        if self.case == 1 {
            "horizon"
        } else if self.is_residual() {
            "correction"
        } else {
            "prediction"
        }
    }

    /// Whether this is a residual operator (a correction to a coarse numerical predictor).
    pub fn is_residual(&self) -> bool {
        self.coarse_step.is_some()
    }

    /// Whether the operator takes the delay as an input (a delay-input P̂).
    pub fn takes_delay(&self) -> bool {
        self.delay_input.is_some()
    }

    /// The model's third input, if any: `reference` (case 1), `coarse_prediction`
    /// (residual) or `delay` (a delay-input P̂).
    pub fn extra_name(&self) -> Option<&'static str> {
        if self.case == 1 {
            Some("reference")
        } else if self.is_residual() {
            Some("coarse_prediction")
        } else if self.takes_delay() {
            Some("delay")
        } else {
            None
        }
    }

    /// Values per row of the third input (0 without one).
    pub fn extra_len(&self) -> usize {
        match self.extra_name() {
            Some("reference") => self.horizon_points * 3 * self.nv,
            Some("delay") => 1,
            Some(_) => self.state_dim,
            None => 0,
        }
    }

    /// Plant steps per RK4 step of a residual operator's base predictor.
    pub fn coarse_steps(&self) -> Option<usize> {
        self.coarse_step.map(|h| (h / self.dt).round() as usize)
    }

    /// Write the card of the exported model `onnx`: `fields` (name, case,
    /// dt, delay, delay_steps, horizon, horizon_points, robot {name, nv,
    /// joint_names}, training, ...) plus the format, the I/O contract and the
    /// file's sha256 and the card's seal ([`CARD_SEAL`]), which this function
    /// adds (a seal among `fields` is replaced). The card is checked as
    /// [`ModelCard::parse`] reads it before it is written, atomically, to
    /// [`card_path`]`(onnx)`.
    pub fn write(onnx: &Path, fields: serde_json::Map<String, Value>) -> Result<ModelCard> {
        let path = card_path(onnx);
        let mut v = serde_json::Map::new();
        v.insert("format".into(), Value::from(CARD_FORMAT));
        v.extend(fields);
        if let Some(Value::Object(d)) = v.get_mut("delay_input") {
            d.insert("padding".into(), Value::from(DELAY_PADDING));
        }
        let probe = Value::Object(v.clone());
        let size = |name: &str| count(&probe, &path, name);
        let case = size("case")? as u8;
        let io = if residual_step(&probe, &path, case)?.is_some() {
            IoContract::residual(size("robot.nv")?, size("delay_steps")?)
        } else if delay_input(&probe, &path, case)?.is_some() {
            IoContract::new(case, size("robot.nv")?, size("delay_steps")?, size("horizon_points")?).with_delay()
        } else if probe.get("system").is_some() {
            IoContract::for_sizes(case, size("system.state_dim")?, size("system.input_dim")?, size("delay_steps")?, size("horizon_points")?)
        } else {
            IoContract::new(case, size("robot.nv")?, size("delay_steps")?, size("horizon_points")?)
        };
        v.insert("io".into(), io.to_json());
        v.insert("onnx_sha256".into(), Value::from(sha256_file(onnx)?));
        let text = sealed_text(v, &path)?;
        let card = ModelCard::parse(&text, &path)?;
        crate::io::write_atomic(&path, text.as_bytes())?;
        Ok(card)
    }

    /// Refuse a model trained for another experiment: the case, the robot's
    /// joints (count, names in order and, when the card has it, the hash of
    /// the dynamics parameters), dt and D must match (a `Config` error naming
    /// the field).
    pub fn check(&self, model: &Model, config: &SimConfig, case: u8) -> Result<()> {
        let mismatch = |field: &str, value: String, expected: String| NopError::Config {
            field: format!("model.{field}"),
            value,
            expected: format!("{expected} (model card {})", self.path.display()),
        };
        if self.case != case {
            return Err(mismatch("case", self.case.to_string(), format!("case {case}: this predictor needs a case-{case} model")));
        }
        if let Some(system) = &self.system {
            return Err(mismatch(
                "system",
                system.clone(),
                format!("a model of robot '{}': this model was trained for the system '{system}'", model.name),
            ));
        }
        let mut ours = model.locked_joints.clone();
        ours.sort_by(|a, b| a.0.cmp(&b.0));
        if self.locked_joints != ours {
            let show = |l: &[(String, f64)]| format!("{{{}}}", l.iter().map(|(n, v)| format!("{n:?}: {v}")).collect::<Vec<_>>().join(", "));
            return Err(mismatch(
                "robot.locked_joints",
                show(&self.locked_joints),
                format!(
                    "{}, the locked joints of robot '{}': the model was trained for the robot with other joints locked (Robot.from_urdf(path, locked_joints=...), --lock NAME=VALUE)",
                    show(&ours),
                    model.name
                ),
            ));
        }
        if self.nv != model.nv() {
            return Err(mismatch("robot.nv", self.nv.to_string(), format!("{} joints of robot '{}'", model.nv(), model.name)));
        }
        if !self.joint_names.is_empty() && self.joint_names != model.joint_names {
            return Err(mismatch("robot.joint_names", format!("{:?}", self.joint_names), format!("{:?}", model.joint_names)));
        }
        let Some(hash) = &self.dynamics_hash else {
            // A card that cannot say which robot it was trained for would run on any robot with these joints.
            return Err(mismatch(
                "robot.dynamics_hash",
                "missing".to_string(),
                format!(
                    "the dynamics_hash of the robot the model was trained for (robot '{}' has {}): re-export the model with this nop, or add robot.dynamics_hash to its card once you know it was trained for this robot",
                    model.name,
                    model.dynamics_hash()
                ),
            ));
        };
        {
            let ours = model.dynamics_hash();
            if *hash != ours {
                return Err(mismatch(
                    "robot.dynamics_hash",
                    hash.clone(),
                    format!(
                        "{ours}, the dynamics of robot '{}': the model was trained for a robot with the same joints but other masses, inertias or geometry",
                        model.name
                    ),
                ));
            }
        }
        self.check_timing(config, &mismatch)
    }

    /// Refuse a model trained for another system (or for a robot): the card's
    /// `system.name`, state and input sizes and state names, the case, dt and
    /// D must match (a `Config` error naming the field).
    pub fn check_system<S: crate::system::System>(&self, system: &S, config: &SimConfig, case: u8) -> Result<()> {
        let mismatch = |field: &str, value: String, expected: String| NopError::Config {
            field: format!("model.{field}"),
            value,
            expected: format!("{expected} (model card {})", self.path.display()),
        };
        if self.case != case {
            return Err(mismatch("case", self.case.to_string(), format!("case {case}: this predictor needs a case-{case} model")));
        }
        match &self.system {
            None => {
                return Err(mismatch(
                    "robot",
                    self.robot.clone(),
                    format!("a model of the system '{}': this model was trained for the robot '{}'", system.name(), self.robot),
                ))
            }
            Some(name) if name != system.name() => {
                return Err(mismatch("system.name", name.clone(), format!("the system '{}'", system.name())));
            }
            Some(_) => {}
        }
        if self.state_dim != system.state_dim() || self.input_dim != system.input_dim() {
            return Err(mismatch(
                "system.state_dim",
                format!("{} states, {} inputs", self.state_dim, self.input_dim),
                format!("{} states and {} inputs of '{}'", system.state_dim(), system.input_dim(), system.name()),
            ));
        }
        if !self.state_names.is_empty() && self.state_names != system.state_names() {
            return Err(mismatch("system.state_names", format!("{:?}", self.state_names), format!("{:?}", system.state_names())));
        }
        self.check_timing(config, &mismatch)
    }

    /// dt and D against the simulation's: a fixed-delay operator needs the
    /// simulation's constant D; a delay-input one any delay (constant or
    /// varying) whose largest value fits its N_max-row history.
    fn check_timing(&self, config: &SimConfig, mismatch: &dyn Fn(&str, String, String) -> NopError) -> Result<()> {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
        if !close(self.dt, config.dt) {
            return Err(mismatch("dt", self.dt.to_string(), format!("the simulation's dt = {}", config.dt)));
        }
        if let Some(d) = &self.delay_input {
            if config.max_delay_steps() > d.max_delay_steps {
                return Err(mismatch(
                    "delay_input.max_delay_steps",
                    d.max_delay_steps.to_string(),
                    format!(
                        "at least {} steps, the simulation's largest delay ({} s, delay_variation '{}'): the operator's history holds {} s",
                        config.max_delay_steps(),
                        config.max_delay_steps() as f64 * config.dt,
                        config.delay_variation.kind(),
                        d.max_delay_steps as f64 * self.dt
                    ),
                ));
            }
            return Ok(());
        }
        if !config.delay_variation.is_constant() {
            return Err(mismatch(
                "delay_input",
                "none".into(),
                format!(
                    "a delay-input model for the simulation's delay_variation '{}': this one was trained for a constant delay of {} s (retrain it on rollouts with that delay_variation)",
                    config.delay_variation.kind(),
                    self.delay
                ),
            ));
        }
        if !close(self.delay, config.delay) || self.delay_steps != config.delay_steps() {
            return Err(mismatch("delay", self.delay.to_string(), format!("the simulation's delay = {} s", config.delay)));
        }
        Ok(())
    }
}
