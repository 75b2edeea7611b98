//! Criterion benches of the predictors and the closed loop on the xArm6
//! (D = 0.2 s, dt = 1 ms). Reference, the paper's public implementation on
//! this machine kind (issue #3): numerical predictor 33 ms at tolerance 1e-6,
//! 20 s closed loop 19.4 s. Targets: numerical ≤ 0.5 ms, Picard (1e-6) ≤ 2 ms,
//! 20 s closed loop ≤ 0.3 s; the coarse numerical predictor at a 20 ms step
//! (issue #10) ≤ 0.05 ms.

use criterion::{criterion_group, criterion_main, Criterion};
use nop_core::sim::simulate::operating_point;
use nop_core::sim::{simulate, Dynamics, NumericalPredictor, PicardPredictor, Reference, Sampling, SimConfig};
use nop_core::system::{run_system, RigidBody, SystemNumerical, SystemSpec, Unicycle};
use std::hint::black_box;

fn predictors(c: &mut Criterion) {
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig::default();
    let (x, line) = operating_point(&model, &config).unwrap();
    let mut dynamics = Dynamics::new(&model, config.dt);
    let mut z = vec![0.0; x.len()];
    let mut group = c.benchmark_group("predictor");
    group.bench_function("numerical/D=0.2s", |b| {
        b.iter(|| NumericalPredictor::exact().predict(&mut dynamics, black_box(&x), &line, 1.0, &mut z).unwrap())
    });
    for ms in [5usize, 20, 50] {
        let mut coarse = NumericalPredictor::with_steps(ms);
        group.bench_function(format!("numerical/D=0.2s/step={ms}ms"), |b| {
            b.iter(|| coarse.predict(&mut dynamics, black_box(&x), &line, 1.0, &mut z).unwrap())
        });
    }
    let mut picard = PicardPredictor::new(1, 1e-6, 500);
    group
        .bench_function("picard/D=0.2s/tol=1e-6", |b| b.iter(|| picard.predict(&mut dynamics, black_box(&x), &line, 1.0, &mut z).unwrap()));
    group.finish();
}

fn closed_loop(c: &mut Criterion) {
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig::default();
    let reference = Reference::from_config(&config, &model);
    let sampling = Sampling::Bounded { h_min: 0.02, h_max: 0.1 };
    let mut group = c.benchmark_group("closed_loop");
    group.sample_size(10);
    group.bench_function("numerical/20s/bounded", |b| {
        b.iter(|| simulate(&model, &config, &sampling, &reference, &mut NumericalPredictor::exact(), black_box(0), 0).unwrap().t.len())
    });
    // The same loop through the generic `System` path (bit-identical results), and the unicycle.
    let body = RigidBody::from_config(&model, &config);
    let spec = SystemSpec { plant: &body, model: &body, config: &config, sampling: &sampling };
    group.bench_function("system/rigid_body/numerical/20s/bounded", |b| {
        b.iter(|| run_system(&spec, &mut SystemNumerical::with_steps(1), black_box(0), 0, true, &mut |_, _, _| Ok(())).unwrap().t.len())
    });
    let unicycle = Unicycle::default();
    let spec = SystemSpec { plant: &unicycle, model: &unicycle, config: &config, sampling: &sampling };
    group.bench_function("system/unicycle/numerical/20s/bounded", |b| {
        b.iter(|| run_system(&spec, &mut SystemNumerical::with_steps(1), black_box(0), 0, true, &mut |_, _, _| Ok(())).unwrap().t.len())
    });
    group.finish();
}

/// One tick of the compensator in Rust (the floor under `nop bench
/// --compensator`'s Python figures): a command between samples (the flow of Ẑ
/// plus the controller) and a sample tick (measure + command), 20 ms-step
/// numerical predictor, D = 0.2 s.
fn compensator(c: &mut Criterion) {
    use nop_core::sim::{Compensator, CompensatorOptions, DelayEstimateOptions};
    let model = nop_core::robot::bundled::xarm6();
    let config = SimConfig { predictor_step: 0.02, ..SimConfig::default() };
    let (x, _) = operating_point(&model, &config).unwrap();
    let options = CompensatorOptions { time_calls: false, ..CompensatorOptions::default() };
    let mut group = c.benchmark_group("compensator");
    // Told the delay, and estimating it within (0.05, 0.5) s (one delay, and one per input).
    let estimates = [
        ("", None),
        ("/estimated", Some(DelayEstimateOptions { min_delay: 0.05, max_delay: 0.5, ..DelayEstimateOptions::default() })),
        (
            "/estimated_per_input",
            Some(DelayEstimateOptions { min_delay: 0.05, max_delay: 0.5, per_input: true, ..DelayEstimateOptions::default() }),
        ),
    ];
    for (suffix, estimate) in estimates {
        let reference = Reference::from_config(&config, &model);
        let mut comp = Compensator::new(&model, &config, Some(reference), NumericalPredictor::from_config(&config), &options).unwrap();
        if let Some(e) = &estimate {
            comp.estimate_delay(e).unwrap();
        }
        comp.measure(0.0, &x).unwrap();
        // Re-measure every 50 ticks (the paper's mean gap is 60 ms): the per-command cost with the
        // measurements' share. The same state measured again and again drifts away from the
        // reference, so the compensator starts over every second (a reset, about 0.1 % of the ticks).
        let mut k = 0usize;
        group.bench_function(format!("command/numerical/step=20ms{suffix}"), |b| {
            b.iter(|| {
                k += 1;
                if k == 1000 {
                    comp.reset().unwrap();
                    k = 0;
                    comp.measure_at_step(0, &x).unwrap();
                } else if k.is_multiple_of(50) {
                    comp.measure_at_step(k, &x).unwrap();
                }
                black_box(comp.command_at_step(k).unwrap()[0])
            })
        });
        if estimate.is_none() {
            group.bench_function("measure+command/numerical/step=20ms", |b| {
                b.iter(|| {
                    k += 1;
                    if k == 1000 {
                        comp.reset().unwrap();
                        k = 0;
                    }
                    comp.measure_at_step(k, black_box(&x)).unwrap();
                    black_box(comp.command_at_step(k).unwrap()[0])
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, predictors, closed_loop, compensator);
criterion_main!(benches);
