//! Criterion benches of the predictors and the closed loop on the xArm6
//! (D = 0.2 s, dt = 1 ms). Reference, the paper's public implementation on
//! this machine kind (issue #3): numerical predictor 33 ms at tolerance 1e-6,
//! 20 s closed loop 19.4 s. Targets: numerical ≤ 0.5 ms, Picard (1e-6) ≤ 2 ms,
//! 20 s closed loop ≤ 0.3 s.

use criterion::{criterion_group, criterion_main, Criterion};
use nop_core::sim::{simulate, DelayLine, Dynamics, NumericalPredictor, PicardPredictor, Predictor, Reference, Sampling, SimConfig};
use std::hint::black_box;

/// A realistic predictor input: the state and delay line after 1 s of the paper's loop.
fn operating_point(model: &nop_core::Model, config: &SimConfig) -> (Vec<f64>, DelayLine) {
    let warm = SimConfig { duration: 1.0, ..config.clone() };
    let r = simulate(model, &warm, &Sampling::Uniform { h: 0.05 }, &Reference::from_config(&warm, model), &mut NumericalPredictor, 0, 0).unwrap();
    let (n, k, d) = (model.nv(), r.t.len(), config.delay_steps());
    let mut line = DelayLine::new(d, &vec![0.0; n]);
    let mut sink = vec![0.0; n];
    for step in k - d..k {
        line.push(&r.u_cmd[step * n..(step + 1) * n], &mut sink);
    }
    (r.x[(k - 1) * 2 * n..k * 2 * n].to_vec(), line)
}

fn predictors(c: &mut Criterion) {
    let model = nop_core::robots::xarm6();
    let config = SimConfig::default();
    let (x, line) = operating_point(&model, &config);
    let mut dynamics = Dynamics::new(&model, config.dt);
    let mut z = vec![0.0; x.len()];
    let mut group = c.benchmark_group("predictor");
    group.bench_function("numerical/D=0.2s", |b| {
        b.iter(|| NumericalPredictor.predict(&mut dynamics, black_box(&x), &line, 1.0, &mut z).unwrap())
    });
    let mut picard = PicardPredictor::new(1, 1e-6, 500);
    group.bench_function("picard/D=0.2s/tol=1e-6", |b| b.iter(|| picard.predict(&mut dynamics, black_box(&x), &line, 1.0, &mut z).unwrap()));
    group.finish();
}

fn closed_loop(c: &mut Criterion) {
    let model = nop_core::robots::xarm6();
    let config = SimConfig::default();
    let reference = Reference::from_config(&config, &model);
    let sampling = Sampling::Bounded { h_min: 0.02, h_max: 0.1 };
    let mut group = c.benchmark_group("closed_loop");
    group.sample_size(10);
    group.bench_function("numerical/20s/bounded", |b| {
        b.iter(|| simulate(&model, &config, &sampling, &reference, &mut NumericalPredictor, black_box(0), 0).unwrap().t.len())
    });
    group.finish();
}

criterion_group!(benches, predictors, closed_loop);
criterion_main!(benches);
