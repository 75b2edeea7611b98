//! Today's closed-loop outputs, bit for bit: the sha256 of every array that
//! `simulate`, `run_loop` (with a plant that is not the model), the generic
//! system loop and dataset generation write, for the classical predictors
//! over every schedule, noise, a coarse step and both delay variations. The
//! digests in `tests/data/loop_fingerprints.json` were written by the commit
//! before the compensator (`NOP_WRITE_FINGERPRINTS=1 cargo test --release
//! --test loop_fingerprints`), those of `extra_fingerprints` by the commit
//! before the one loop driver and rollout generator; a refactor of the loop
//! must keep them. All were rewritten once, on purpose, when nop's own
//! `trig::sin_cos` replaced libm's for the joint angles (the batched dynamics
//! need one in SIMD registers): before rewriting, 20 s closed loops of the
//! numerical and Picard predictors on the xArm6 (seeds 0, 1) moved by at most
//! 2e-14 relative, `aba` at 2000 random states by 1.4e-13.
//! (The neural predictors are compared the same way in
//! `tests/test_compensator.py`; ONNX Runtime's kernels vary with the CPU,
//! so their digests are not committed.)

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize};

use nop_core::robot::bundled;
use nop_core::rollouts::{generate, DatasetArrays, RolloutOptions};
use nop_core::sim::simulate::{run_loop, LoopSpec};
use nop_core::sim::{
    AdaptationOptions, DelayVariation, NoPrediction, NumericalPredictor, PicardPredictor, Predictor, Reference, Sampling, SimConfig,
    SimResult,
};
use nop_core::system::{run_system, SystemNumerical, SystemResult, SystemSpec, Unicycle};
use nop_core::Model;
use sha2::{Digest, Sha256};

fn digest(parts: &[&[f64]], ints: &[&[usize]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        for v in *p {
            h.update(v.to_bits().to_le_bytes());
        }
    }
    for p in ints {
        h.update((p.len() as u64).to_le_bytes());
        for v in *p {
            h.update((*v as u64).to_le_bytes());
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn sim_digest(r: &SimResult) -> String {
    let stats: Vec<f64> = r.stats.iter().map(|(_, v)| *v).collect();
    digest(
        &[&r.t, &r.x, &r.x_meas, &r.z, &r.x_des, &r.u_cmd, &r.u_applied, &stats],
        &[&r.schedule.sample_steps, &r.schedule.dropped_steps, &r.horizon_steps],
    )
}

fn system_digest(r: &SystemResult) -> String {
    digest(
        &[&r.t, &r.x, &r.x_meas, &r.z, &r.x_des, &r.u_cmd, &r.u_applied],
        &[&r.schedule.sample_steps, &r.schedule.dropped_steps, &r.horizon_steps],
    )
}

fn predictor(name: &str, config: &SimConfig) -> Box<dyn Predictor + Send> {
    match name {
        "none" => Box::new(NoPrediction),
        "numerical" => Box::new(NumericalPredictor::from_config(config)),
        "picard" => Box::new(PicardPredictor::from_config(config)),
        other => panic!("{other}"),
    }
}

fn run(plant: &Model, model: &Model, config: &SimConfig, sampling: &Sampling, name: &str, seed: u64) -> String {
    let reference = Reference::from_config(config, model);
    let spec = LoopSpec { plant, model, config, sampling, reference: &reference, adaptation: None, delays: Default::default() };
    let mut p = predictor(name, config);
    let mut lines = Vec::new();
    // The observer sees the delay line; fold a few of its entries into the digest too.
    let r = run_loop(&spec, p.as_mut(), seed, 3, true, &mut |k, _, line| {
        if k % 97 == 0 && !line.is_empty() {
            lines.extend_from_slice(line.get(line.len() - 1));
            lines.push(line.len() as f64);
        }
        Ok(())
    });
    // A divergence is an output too: its message names the step and the value.
    match r {
        Ok(r) => format!("{}:{}", sim_digest(&r), digest(&[&lines], &[])),
        Err(e) => format!("error {e}:{}", digest(&[&lines], &[])),
    }
}

fn fingerprints() -> BTreeMap<String, String> {
    let model = bundled::xarm6();
    let base = SimConfig { duration: 2.0, ..SimConfig::default() };
    let schedules = [
        ("paper", Sampling::paper()),
        ("uniform", Sampling::Uniform { h: 0.05 }),
        ("dropout", Sampling::Dropout { base: Box::new(Sampling::paper()), p: 0.3 }),
        ("at", Sampling::At { times: vec![0.013, 0.4, 0.41, 1.5] }),
    ];
    let mut out = BTreeMap::new();
    for (sname, sampling) in &schedules {
        for p in ["none", "numerical", "picard"] {
            // Without compensation the arm diverges after about 1.2 s.
            let config = if p == "none" { SimConfig { duration: 1.0, ..base.clone() } } else { base.clone() };
            out.insert(format!("xarm6/{p}/{sname}"), run(&model, &model, &config, sampling, p, 1));
        }
    }
    let coarse = SimConfig { predictor_step: 0.02, torque_noise_std: 0.02, ..base.clone() };
    for p in ["numerical", "picard"] {
        out.insert(format!("xarm6/{p}/coarse+torque_noise"), run(&model, &model, &coarse, &Sampling::paper(), p, 2));
    }
    let varying = [
        ("sinusoid", DelayVariation::Sinusoid { amplitude: 0.05, frequency: 3.0 }),
        ("piecewise", DelayVariation::Piecewise { times: vec![0.5, 1.2], delays: vec![0.25, 0.1] }),
    ];
    for (vname, variation) in varying {
        let config = SimConfig { delay_variation: variation, ..base.clone() };
        for p in ["none", "numerical"] {
            let config = if p == "none" { SimConfig { duration: 1.0, ..config.clone() } } else { config.clone() };
            out.insert(format!("xarm6/{p}/varying_{vname}"), run(&model, &model, &config, &Sampling::paper(), p, 4));
        }
    }
    let payload = model.with_payload(1.0, [0.0, 0.0, 0.05], [[0.0; 3]; 3], None).unwrap();
    out.insert("xarm6/numerical/payload_plant".into(), run(&payload, &model, &base, &Sampling::paper(), "numerical", 5));
    let friction = model.with_joint_friction(&[0.5; 6], &[0.0; 6], 0.01).unwrap();
    let sub = SimConfig { plant_substeps: 4, ..base.clone() };
    out.insert("xarm6/numerical/friction_plant".into(), run(&friction, &model, &sub, &Sampling::paper(), "numerical", 6));
    let zero_delay = SimConfig { delay: 0.0, ..base.clone() };
    out.insert("xarm6/numerical/no_delay".into(), run(&model, &model, &zero_delay, &Sampling::paper(), "numerical", 7));

    // The generic loop with the unicycle.
    let unicycle = Unicycle::default();
    let config = SimConfig { duration: 3.0, ..SimConfig::default() };
    for (sname, sampling) in &schedules[..3] {
        let spec = SystemSpec { plant: &unicycle, model: &unicycle, config: &config, sampling };
        let r = run_system(&spec, &mut SystemNumerical::with_steps(1), 8, 0, true, &mut |_, _, _| Ok(())).unwrap();
        out.insert(format!("unicycle/numerical/{sname}"), system_digest(&r));
    }

    // Dataset arrays.
    let config = SimConfig { duration: 1.0, noise_std_q: 0.01, noise_std_v: 0.01, ..SimConfig::default() };
    let options =
        RolloutOptions { n_pairs: 130, stride: 20, random_phases: true, amplitude_range: [0.1, 0.4], ..RolloutOptions::default() };
    let d = generate::<f64>(&model, None, &config, &options, 9, &AtomicBool::new(false), &AtomicUsize::new(0)).unwrap();
    let rollout: Vec<usize> = d.rollout.iter().map(|&r| r as usize).collect();
    out.insert(
        "xarm6/dataset".into(),
        digest(&[&d.measurement, &d.input_history, &d.prediction, &d.horizon, &d.reference, &d.time, &d.delay], &[&rollout]),
    );
    extra_fingerprints(&model, &mut out);
    out
}

fn dataset_digest<T: nop_core::rollouts::Store + Into<f64>>(d: &DatasetArrays<T>) -> String {
    let f = |a: &[T]| a.iter().map(|&v| v.into()).collect::<Vec<f64>>();
    let rollout: Vec<usize> = d.rollout.iter().map(|&r| r as usize).collect();
    digest(&[&f(&d.measurement), &f(&d.input_history), &f(&d.prediction), &f(&d.horizon), &f(&d.reference), &d.time, &d.delay], &[&rollout])
}

/// Cases added for the merge of the two loop drivers and the two rollout
/// paths (issue 24), written by the commit before it: an adapting robot loop,
/// the unicycle with input noise, plant sub-steps and a varying delay, and the
/// datasets of a robot with a plant, under a varying delay, in f32, and of the unicycle.
fn extra_fingerprints(model: &Model, out: &mut BTreeMap<String, String>) {
    let base = SimConfig { duration: 2.0, ..SimConfig::default() };
    let payload = model.with_payload(1.0, [0.0, 0.0, 0.05], [[0.0; 3]; 3], None).unwrap();
    let reference = Reference::from_config(&base, model);
    let options = AdaptationOptions { damping: true, ..AdaptationOptions::default() };
    let sampling = Sampling::paper();
    let spec = LoopSpec {
        plant: &payload,
        model,
        config: &base,
        sampling: &sampling,
        reference: &reference,
        adaptation: Some(&options),
        delays: Default::default(),
    };
    let r = run_loop(&spec, &mut NumericalPredictor::exact(), 10, 1, true, &mut |_, _, _| Ok(())).unwrap();
    let a = r.adaptation.as_ref().unwrap();
    let counts = [a.stats.updates as usize, a.stats.rejected as usize, a.stats.projected as usize, a.stats.skipped as usize];
    out.insert(
        "xarm6/numerical/adapting_payload_plant".into(),
        format!("{}:{}", sim_digest(&r), digest(&[&a.t, &a.estimates, &a.standard_errors, &a.nominal], &[&counts])),
    );

    let unicycle = Unicycle::default();
    let noisy = SimConfig { duration: 3.0, torque_noise_std: 0.02, noise_std_q: 0.01, plant_substeps: 3, ..SimConfig::default() };
    let varying = SimConfig { delay_variation: DelayVariation::Sinusoid { amplitude: 0.05, frequency: 3.0 }, ..noisy.clone() };
    for (name, config) in [("torque_noise+substeps", &noisy), ("varying_sinusoid", &varying)] {
        let spec = SystemSpec { plant: &unicycle, model: &unicycle, config, sampling: &sampling };
        let r = run_system(&spec, &mut SystemNumerical::with_steps(1), 11, 2, true, &mut |_, _, _| Ok(())).unwrap();
        out.insert(format!("unicycle/numerical/{name}"), sim_digest(&r));
    }

    let (cancel, done) = (AtomicBool::new(false), AtomicUsize::new(0));
    let config = SimConfig { duration: 1.0, noise_std_q: 0.01, noise_std_v: 0.01, plant_substeps: 2, ..SimConfig::default() };
    let options = RolloutOptions { n_pairs: 70, stride: 30, amplitude_range: [0.1, 0.4], ..RolloutOptions::default() };
    let d = generate::<f64>(model, Some(&payload), &config, &options, 12, &cancel, &done).unwrap();
    out.insert("xarm6/dataset/payload_plant".into(), dataset_digest(&d));
    let d = generate::<f32>(model, None, &config, &options, 13, &cancel, &done).unwrap();
    out.insert("xarm6/dataset/f32".into(), dataset_digest(&d));
    let varying = SimConfig { delay_variation: DelayVariation::Sinusoid { amplitude: 0.05, frequency: 3.0 }, ..config.clone() };
    let d = generate::<f64>(model, None, &varying, &options, 14, &cancel, &done).unwrap();
    out.insert("xarm6/dataset/varying_sinusoid".into(), dataset_digest(&d));
    let config = SimConfig { duration: 2.0, noise_std_q: 0.01, initial_state_range: 0.2, ..SimConfig::default() };
    let options = RolloutOptions { n_pairs: 45, stride: 50, horizon: 0.02, ..RolloutOptions::default() };
    let d = nop_core::system::rollouts::generate::<_, f64>(&unicycle, &config, &options, 15, &cancel, &done).unwrap();
    out.insert("unicycle/dataset".into(), dataset_digest(&d));
}

#[test]
fn closed_loop_outputs_are_todays_bit_for_bit() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/loop_fingerprints.json");
    let now = fingerprints();
    if std::env::var_os("NOP_WRITE_FINGERPRINTS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, serde_json::to_string_pretty(&now).unwrap() + "\n").unwrap();
        return;
    }
    let text = std::fs::read_to_string(&path).expect("tests/data/loop_fingerprints.json");
    let before: BTreeMap<String, String> = serde_json::from_str(&text).unwrap();
    assert_eq!(before.keys().collect::<Vec<_>>(), now.keys().collect::<Vec<_>>(), "the same cases");
    let changed: Vec<&String> = now.iter().filter(|(k, v)| before[*k] != **v).map(|(k, _)| k).collect();
    assert!(changed.is_empty(), "outputs changed for {changed:?}");
}
