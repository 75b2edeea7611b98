//! Criterion benches of the dynamics on the bundled xArm6, one core.
//! Reference (SPEC.md §4, this machine kind): Pinocchio C++ rnea 0.77 µs,
//! aba 1.6 µs, crba 0.54 µs.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn dynamics(c: &mut Criterion) {
    let model = nop_core::robots::xarm6();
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
}

criterion_group!(benches, dynamics);
criterion_main!(benches);
