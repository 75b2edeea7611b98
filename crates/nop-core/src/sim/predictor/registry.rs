//! The predictors by name: which names exist, which a guard checks, and where
//! a neural predictor's model comes from (the one the caller gives, else the
//! bundled one from the folder the caller names).
//!
//! Every front end (the Python bindings, the closed loop, the benches) makes
//! its predictors here, so a name, its guard rule and its model lookup are
//! defined once.

use std::path::{Path, PathBuf};

use crate::error::{NopError, Result};
use crate::neural::{Inference, ModelCard, Operator, OperatorOptions};
use crate::sim::config::SimConfig;
use crate::sim::predictor::{
    Case1Predictor, Case2Predictor, GuardedPredictor, NoPrediction, NumericalPredictor, PicardPredictor, Plant, Predictor,
    ResidualPredictor,
};

/// The predictors of a robot's loop, by name. A name with the suffix
/// [`GUARD_SUFFIX`] is that neural predictor checked by [`GuardedPredictor`].
pub const PREDICTORS: &[&str] = &["none", "numerical", "picard", "case1", "case2", "residual", "case1+guard", "case2+guard"];

/// The predictors of a system's loop (the unicycle): the robot's, but Case 1,
/// whose operator reads a robot's joint reference (given a model anyway, it is
/// refused with that reason when the loop prepares it).
pub const SYSTEM_PREDICTORS: &[&str] = &["none", "numerical", "picard", "case2", "case2+guard", "residual"];

/// The suffix of a guarded neural predictor's name.
pub const GUARD_SUFFIX: &str = "+guard";

/// The predictors a guard can check (`"case1+guard"`, `"case2+guard"`).
pub const GUARDABLE: &[&str] = &["case1", "case2"];

/// The predictors that read a model file (`model=`); for the others a model is refused.
pub const READS_MODEL: &[&str] = &["case1", "case2", "residual"];

/// A model shipped with nop: its key, its file stem in the bundled folder and
/// the command that trains it.
#[derive(Clone, Copy, Debug)]
pub struct BundledModel {
    /// The key: "1" (M̂), "2" (P̂), "case1_envelope", "case2_envelope", "residual".
    pub key: &'static str,
    /// The file stem: `<stem>.onnx` with its card `<stem>.json`.
    pub stem: &'static str,
    /// How to make it again.
    pub trained_by: &'static str,
}

/// The bundled models: the paper's FNOs (1, 2), the envelope-trained FNOs and the residual operator.
pub const BUNDLED: &[BundledModel] = &[
    BundledModel { key: "1", stem: "xarm6_case1", trained_by: "training/train_fno.py --case 1" },
    BundledModel { key: "2", stem: "xarm6_case2", trained_by: "training/train_fno.py --case 2" },
    BundledModel {
        key: "case1_envelope",
        stem: "xarm6_case1_envelope",
        trained_by: "training/train_fno.py --case 1 (README: Training for the envelope)",
    },
    BundledModel {
        key: "case2_envelope",
        stem: "xarm6_case2_envelope",
        trained_by: "training/train_fno.py --case 2 (README: Training for the envelope)",
    },
    BundledModel { key: "residual", stem: "xarm6_residual", trained_by: "training/train_residual.py" },
];

/// The bundled model `key` (a [`BUNDLED`] key) in the folder `dir`: a
/// `Config` error naming `case` for an unknown key, an `Io` error when the
/// file is missing (with the command that trains it).
pub fn bundled_model(dir: &Path, key: &str) -> Result<PathBuf> {
    let entry = BUNDLED.iter().find(|b| b.key == key).ok_or_else(|| {
        let keys: Vec<String> = BUNDLED.iter().skip(2).map(|b| format!("{:?}", b.key)).collect();
        NopError::config("case", key, format!("1 (M̂), 2 (P̂), {}", keys.join(", ")))
    })?;
    let path = dir.join(format!("{}.onnx", entry.stem));
    if !path.exists() {
        return Err(NopError::io(&path, format!("the bundled model is missing (train it with {})", entry.trained_by)));
    }
    Ok(path)
}

/// Where a neural predictor's operator comes from, and how it runs.
#[derive(Clone, Debug, Default)]
pub struct ModelSource {
    /// An exported operator (.onnx with its card beside it); `None`: the
    /// bundled one of the predictor's case.
    pub model: Option<PathBuf>,
    /// The folder of the bundled models ([`BUNDLED`]); `None`: nothing is
    /// bundled for this plant, so a neural predictor needs `model`.
    pub bundled: Option<PathBuf>,
    /// ONNX Runtime intra-op threads (≥ 1). Default 1 (0 here reads as 1).
    pub threads: usize,
    /// The ONNX Runtime library; default [`crate::neural::find_library`].
    pub library: Option<PathBuf>,
    /// The inference path; `None` (default): the model card's (`inference`;
    /// ONNX Runtime when the card says nothing).
    pub inference: Option<Inference>,
}

impl ModelSource {
    fn threads(&self) -> usize {
        self.threads.max(1)
    }
}

/// Load an operator from `path`, or the bundled model of `case` (1 or 2)
/// when `path` is `None`; a loaded model of another case than `case` is a
/// `Config` error naming `case`.
pub fn load_operator(path: Option<PathBuf>, case: Option<u8>, source: &ModelSource) -> Result<Operator> {
    crate::limits::check_threads("threads", source.threads())?;
    let path = match (path, case) {
        (Some(p), _) => p,
        (None, Some(c)) => match &source.bundled {
            Some(dir) => bundled_model(dir, &c.to_string())?,
            None => {
                return Err(NopError::config(
                    "model",
                    "None",
                    format!("an exported case-{c} model (.onnx with its card): none is bundled here"),
                ))
            }
        },
        (None, None) => return Err(NopError::config("case", "None", "path= (an exported .onnx file) or case= (1 for M̂, 2 for P̂)")),
    };
    let options = OperatorOptions {
        threads: source.threads(),
        library: source.library.clone(),
        inference: source.inference,
        ..OperatorOptions::new(path)
    };
    let op = Operator::load(&options)?;
    if let Some(c) = case {
        if op.card.case != c {
            return Err(NopError::config(
                "case",
                c,
                format!("case {} ({} is a case-{} model)", op.card.case, options.model.display(), op.card.case),
            ));
        }
    }
    Ok(op)
}

/// A predictor made by [`make_predictor`], with its neural model's card.
pub struct MadePredictor<P: Plant> {
    /// The predictor, ready for the loop's `prepare`.
    pub predictor: Box<dyn Predictor<P> + Send>,
    /// The model card of a neural predictor (`None` for a classical one).
    pub card: Option<ModelCard>,
}

/// The predictor `name` (one of `names`: [`PREDICTORS`] for a robot,
/// [`SYSTEM_PREDICTORS`] for a system) for `config`, a neural one's operator
/// from `source` (the caller's model, else the bundled one). An unknown name
/// is a `Config` error naming `predictor` with the names `names` holds.
pub fn make_predictor<P: Plant + 'static>(
    name: &str,
    names: &[&str],
    config: &SimConfig,
    source: &ModelSource,
) -> Result<MadePredictor<P>> {
    if let Some(base) = name.strip_suffix(GUARD_SUFFIX).filter(|b| GUARDABLE.contains(b) && names.contains(&name)) {
        let inner = make_predictor::<P>(base, names, config, source)?;
        let envelope = inner.card.as_ref().and_then(|c| c.envelope.clone());
        return Ok(MadePredictor { predictor: Box::new(GuardedPredictor::new(inner.predictor, config, envelope)), card: inner.card });
    }
    // Case 1 on a system's list is still made when a model is given: the loop refuses it with the reason.
    let listed = names.contains(&name) || (name == "case1" && source.model.is_some());
    if listed && source.model.is_some() && !READS_MODEL.contains(&name) {
        // A model file would be silently unused: refuse it by name.
        let model = source.model.as_deref().map(|p| p.display().to_string()).unwrap_or_default();
        return Err(NopError::config(
            "model",
            model,
            format!("None for the predictor {name:?} (a model file is read by the neural ones: {})", READS_MODEL.join(", ")),
        ));
    }
    let neural = |case: Option<u8>| {
        let op = load_operator(source.model.clone(), if source.model.is_none() { case } else { None }, source)?;
        let card = op.card.clone();
        Ok::<_, NopError>((op, card))
    };
    let (predictor, card): (Box<dyn Predictor<P> + Send>, Option<ModelCard>) = match name {
        _ if !listed => return Err(unknown(name, names)),
        "none" => (Box::new(NoPrediction), None),
        "numerical" => (Box::new(NumericalPredictor::from_config(config)), None),
        "picard" => (Box::new(PicardPredictor::from_config(config)), None),
        "case1" => {
            let (op, card) = neural(Some(1))?;
            (Box::new(Case1Predictor::new(op)), Some(card))
        }
        "case2" => {
            let (op, card) = neural(Some(2))?;
            (Box::new(Case2Predictor::new(op)), Some(card))
        }
        "residual" => {
            let path = match (&source.model, &source.bundled) {
                (Some(p), _) => p.clone(),
                (None, Some(dir)) => bundled_model(dir, "residual")?,
                (None, None) => {
                    return Err(NopError::config("model", "None", "an exported residual model (.onnx with its card): none is bundled here"))
                }
            };
            let op = load_operator(Some(path), None, source)?;
            let card = op.card.clone();
            (Box::new(ResidualPredictor::new(op)?), Some(card))
        }
        _ => return Err(unknown(name, names)),
    };
    Ok(MadePredictor { predictor, card })
}

fn unknown(name: &str, names: &[&str]) -> NopError {
    let quoted: Vec<String> = names.iter().map(|p| format!("{p:?}")).collect();
    NopError::config_debug("predictor", name, format!("one of {}", quoted.join(", ")))
}

/// The predictor name a compensator runs for `name` and `guard`: the neural
/// predictors ("case1", "case2") are guarded unless `guard` is `Some(false)`
/// (in a real loop a wrong prediction is a diverged arm, not a bad number);
/// `guard = Some(true)` on a classical predictor, or `Some(false)` on a
/// "+guard" name, is a [`NopError::Config`] naming `guard`.
pub fn with_guard_default(name: &str, guard: Option<bool>) -> Result<String> {
    let base = name.strip_suffix(GUARD_SUFFIX);
    match (base, guard) {
        (Some(_), Some(false)) => Err(NopError::config("guard", false, format!("True or None for {name:?} (or the unguarded name)"))),
        (Some(_), _) => Ok(name.to_string()),
        (None, None | Some(true)) if GUARDABLE.contains(&name) => Ok(format!("{name}{GUARD_SUFFIX}")),
        (None, Some(true)) => Err(NopError::config(
            "guard",
            true,
            format!("False or None for {name:?}: the guard checks a neural predictor ({})", GUARDABLE.join(", ")),
        )),
        (None, _) => Ok(name.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::system::Unicycle;

    fn field(e: NopError) -> String {
        match e {
            NopError::Config { field, .. } => field,
            other => panic!("a Config error, got {other}"),
        }
    }

    #[test]
    fn every_classical_name_is_made_and_unknown_names_are_refused_with_the_list() {
        let config = SimConfig::default();
        for name in ["none", "numerical", "picard"] {
            let made = make_predictor::<crate::Model>(name, PREDICTORS, &config, &ModelSource::default()).unwrap();
            assert!(made.card.is_none());
            assert!(!made.predictor.name().is_empty());
            make_predictor::<Unicycle>(name, SYSTEM_PREDICTORS, &config, &ModelSource::default()).unwrap();
        }
        let Err(e) = make_predictor::<crate::Model>("rk5", PREDICTORS, &config, &ModelSource::default()) else { panic!("rk5 made") };
        assert!(e.to_string().contains("\"case1+guard\""), "{e}");
        assert_eq!(field(e), "predictor");
        // Case 1 is not a system's predictor, nor its guarded form.
        for name in ["case1", "case1+guard"] {
            let Err(e) = make_predictor::<Unicycle>(name, SYSTEM_PREDICTORS, &config, &ModelSource::default()) else {
                panic!("{name} made")
            };
            assert_eq!(field(e), "predictor");
        }
    }

    #[test]
    fn a_neural_predictor_without_a_model_or_bundled_folder_names_model() {
        let config = SimConfig::default();
        for name in ["case2", "case2+guard", "residual"] {
            let Err(e) = make_predictor::<Unicycle>(name, SYSTEM_PREDICTORS, &config, &ModelSource::default()) else {
                panic!("{name} made")
            };
            assert_eq!(field(e), "model", "{name}");
        }
    }

    #[test]
    fn bundled_lookup_refuses_unknown_keys_and_names_the_missing_file_and_its_recipe() {
        let dir = std::env::temp_dir().join(format!("nop-registry-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(field(bundled_model(&dir, "3").unwrap_err()), "case");
        match bundled_model(&dir, "residual").unwrap_err() {
            NopError::Io { path, message } => {
                assert!(path.ends_with("xarm6_residual.onnx"), "{path}");
                assert!(message.contains("train_residual.py"), "{message}");
            }
            other => panic!("an Io error, got {other}"),
        }
        std::fs::write(dir.join("xarm6_case2.onnx"), b"").unwrap();
        assert_eq!(bundled_model(&dir, "2").unwrap(), dir.join("xarm6_case2.onnx"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
