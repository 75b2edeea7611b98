//! Criterion benches of the dynamics on the bundled xArm6, one core.
//! Reference (SPEC.md §4, this machine kind): Pinocchio C++ rnea 0.77 µs,
//! aba 1.6 µs, crba 0.54 µs.

use criterion::{criterion_group, criterion_main, Criterion};
use nop_core::math::lanes::Lanes;
use std::hint::black_box;

fn dynamics(c: &mut Criterion) {
    let model = nop_core::robot::bundled::xarm6();
    let mut data = nop_core::Data::new(&model);
    let q = [0.1, -0.4, 0.3, 0.8, -0.2, 0.5];
    let v = [0.5, 0.1, -0.3, 0.2, 0.9, -1.0];
    let a = [1.0, 2.0, -1.0, 0.5, 0.0, 3.0];
    c.bench_function("rnea/xarm6", |b| {
        b.iter(|| nop_core::rnea(&model, &mut data, black_box(&q), black_box(&v), black_box(&a)).unwrap()[0])
    });
    c.bench_function("aba/xarm6", |b| b.iter(|| nop_core::aba(&model, &mut data, black_box(&q), black_box(&v), black_box(&a)).unwrap()[0]));
    c.bench_function("crba/xarm6", |b| b.iter(|| nop_core::crba(&model, &mut data, black_box(&q)).unwrap()[0]));
    c.bench_function("nonlinear_effects/xarm6", |b| {
        b.iter(|| nop_core::nonlinear_effects(&model, &mut data, black_box(&q), black_box(&v)).unwrap()[0])
    });
    c.bench_function("gravity/xarm6", |b| b.iter(|| nop_core::gravity(&model, &mut data, black_box(&q)).unwrap()[0]));
    // Four robots in one batched call, against aba/xarm6 × 4 (the vectorised environment's plant).
    let lanes =
        |x: &[f64]| -> Vec<Lanes> { x.iter().enumerate().map(|(i, v)| Lanes([*v, v + 0.1, v - 0.2, v + 0.3 * i as f64])).collect() };
    let (ql, vl, al) = (lanes(&q), lanes(&v), lanes(&a));
    let mut batch = nop_core::Data::<Lanes>::lanes(&model).unwrap();
    c.bench_function("aba_lanes/xarm6 (4 robots)", |b| {
        b.iter(|| nop_core::aba_lanes(&model, &mut batch, black_box(&ql), black_box(&vl), black_box(&al)).unwrap()[0])
    });
    let mut one = nop_core::sim::Dynamics::new(&model, 0.001);
    let x0: Vec<f64> = q.iter().chain(&v).copied().collect();
    c.bench_function("rk4_step/xarm6 × 4", |b| {
        b.iter(|| {
            let mut x = x0.clone();
            for _ in 0..4 {
                one.rk4_step(&mut x, black_box(&a));
            }
            x[0]
        })
    });
    let mut four = nop_core::sim::DynamicsLanes::new(nop_core::sim::integrator::ModelRef::Borrowed(&model), 0.001).unwrap();
    let xl = lanes(&x0);
    c.bench_function("rk4_step_lanes/xarm6 (4 robots)", |b| {
        b.iter(|| {
            let mut x = xl.clone();
            four.rk4_step(&mut x, black_box(&al)).unwrap();
            x[0].0[0]
        })
    });
}

criterion_group!(benches, dynamics);
criterion_main!(benches);
