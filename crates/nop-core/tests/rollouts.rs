//! Dataset generation: reproducible across threads, labels exact.

use std::sync::atomic::{AtomicBool, AtomicUsize};

use nop_core::robot::bundled;
use nop_core::rollouts::{generate, generate_range, label_pair, DatasetArrays, RolloutOptions};
use nop_core::sim::{simulate, NumericalPredictor, Reference, Sampling, SimConfig};
use nop_core::NopError;

fn small() -> (SimConfig, RolloutOptions) {
    let config = SimConfig { duration: 1.0, noise_std_q: 0.01, noise_std_v: 0.01, ..SimConfig::default() };
    let options = RolloutOptions { n_pairs: 130, stride: 20, ..RolloutOptions::default() };
    (config, options)
}

fn run_with_threads(threads: usize, config: &SimConfig, options: &RolloutOptions, seed: u64) -> nop_core::rollouts::DatasetArrays<f64> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    let model = bundled::xarm6();
    pool.install(|| generate::<f64>(&model, None, config, options, seed, &AtomicBool::new(false), &AtomicUsize::new(0))).unwrap()
}

#[test]
fn identical_on_one_and_two_threads_and_seeds_differ() {
    let (config, options) = small();
    let a = run_with_threads(1, &config, &options, 5);
    let b = run_with_threads(2, &config, &options, 5);
    assert_eq!(a.measurement, b.measurement);
    assert_eq!(a.input_history, b.input_history);
    assert_eq!(a.prediction, b.prediction);
    assert_eq!(a.horizon, b.horizon);
    assert_eq!(a.reference, b.reference);
    assert_eq!(a.rollout.iter().max(), Some(&2), "130 pairs = 3 rollouts of 50");
    let c = run_with_threads(2, &config, &options, 6);
    assert_ne!(a.measurement, c.measurement);
}

#[test]
fn rollout_ranges_concatenate_to_the_whole_run_bit_for_bit() {
    let (config, options) = small(); // 130 pairs: rollouts of 50, 50 and 30
    let model = bundled::xarm6();
    let whole = run_with_threads(2, &config, &options, 5);
    let range = |r: std::ops::Range<usize>| -> DatasetArrays<f64> {
        generate_range(&model, None, &config, &options, 5, r, &AtomicBool::new(false), &AtomicUsize::new(0)).unwrap()
    };
    let parts = [range(0..1), range(1..3)];
    assert_eq!(parts.iter().map(|p| p.time.len()).collect::<Vec<_>>(), [50, 80], "the last rollout cut at n_pairs");
    let cat = |f: fn(&DatasetArrays<f64>) -> &Vec<f64>| parts.iter().flat_map(|p| f(p).iter().copied()).collect::<Vec<f64>>();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
    assert_eq!(bits(&cat(|p| &p.measurement)), bits(&whole.measurement));
    assert_eq!(bits(&cat(|p| &p.input_history)), bits(&whole.input_history));
    assert_eq!(bits(&cat(|p| &p.prediction)), bits(&whole.prediction));
    assert_eq!(bits(&cat(|p| &p.horizon)), bits(&whole.horizon));
    assert_eq!(bits(&cat(|p| &p.reference)), bits(&whole.reference));
    assert_eq!(bits(&cat(|p| &p.time)), bits(&whole.time));
    assert_eq!(parts.iter().flat_map(|p| p.rollout.iter().copied()).collect::<Vec<u32>>(), whole.rollout);
    // Ranges outside the run, or empty, are ConfigErrors naming `rollouts`.
    for (start, end) in [(0, 0), (2, 1), (0, 4), (3, 4)] {
        let bad = start..end;
        let err = generate_range::<f64>(&model, None, &config, &options, 5, bad.clone(), &AtomicBool::new(false), &AtomicUsize::new(0));
        assert!(matches!(err, Err(NopError::Config { ref field, .. }) if field == "rollouts"), "{bad:?}: {:?}", err.err());
    }
}

#[test]
fn stored_labels_are_recomputed_exactly() {
    let (config, options) = small();
    let model = bundled::xarm6();
    let d = run_with_threads(2, &config, &options, 1);
    let (n, w, delay, points) = (6, 12, 200, 51);
    for j in [0, 1, 49, 50, 77, 129] {
        let (p0, horizon) = label_pair(
            &model,
            &config,
            &d.measurement[j * w..(j + 1) * w],
            &d.input_history[j * delay * n..(j + 1) * delay * n],
            &d.reference[j * points * 3 * n..(j + 1) * points * 3 * n],
        )
        .unwrap();
        assert_eq!(&p0[..], &d.prediction[j * w..(j + 1) * w]);
        assert_eq!(&horizon[..], &d.horizon[j * points * w..(j + 1) * points * w]);
        assert_eq!(&horizon[..w], &p0[..], "the horizon starts at P(0)");
    }
}

#[test]
fn noise_free_labels_are_the_plant_state_one_delay_later() {
    let model = bundled::xarm6();
    let config = SimConfig { duration: 1.0, noise_std_q: 0.0, noise_std_v: 0.0, ..SimConfig::default() };
    let options = RolloutOptions { n_pairs: 50, ..RolloutOptions::default() };
    let d = run_with_threads(2, &config, &options, 9);
    // The same rollout, recorded: rollout 0 of seed 9.
    let full = SimConfig { duration: 1.0 + config.delay, ..config.clone() };
    let r =
        simulate(&model, &full, &options.sampling, &Reference::from_config(&full, &model), &mut NumericalPredictor::exact(), 9, 0).unwrap();
    for j in 0..50 {
        let k = (d.time[j] / config.dt).round() as usize;
        let later = &r.x[(k + 200) * 12..(k + 201) * 12];
        let err = d.prediction[j * 12..(j + 1) * 12].iter().zip(later).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-9, "pair {j}: |P(0) - X(T + D)| = {err:e}");
        assert_eq!(&d.measurement[j * 12..(j + 1) * 12], &r.x[k * 12..(k + 1) * 12]);
    }
}

#[test]
fn invalid_options_are_config_errors() {
    let model = bundled::xarm6();
    let config = SimConfig::default();
    let bad =
        |o: RolloutOptions, c: &SimConfig| match generate::<f32>(&model, None, c, &o, 0, &AtomicBool::new(false), &AtomicUsize::new(0)) {
            Err(NopError::Config { field, .. }) => field,
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("accepted"),
        };
    assert_eq!(bad(RolloutOptions { n_pairs: 0, ..Default::default() }, &config), "n_pairs");
    assert_eq!(bad(RolloutOptions { horizon: 0.0505, ..Default::default() }, &config), "horizon");
    assert_eq!(bad(RolloutOptions { amplitude_range: [0.3, 0.1], ..Default::default() }, &config), "amplitude_range");
    assert_eq!(
        bad(RolloutOptions { sampling: Sampling::Bounded { h_min: 0.1, h_max: 0.05 }, ..Default::default() }, &config),
        "sampling.h_min"
    );
    assert_eq!(bad(RolloutOptions::default(), &SimConfig { delay: 0.0, ..SimConfig::default() }), "delay");
}

#[test]
fn cancel_stops_with_interrupted() {
    let model = bundled::xarm6();
    let (config, options) = small();
    let r = generate::<f64>(&model, None, &config, &options, 0, &AtomicBool::new(true), &AtomicUsize::new(0));
    assert!(matches!(r, Err(NopError::Interrupted)));
}
