//! Criterion bench of the vectorised environment (`nop.gym`'s core): one
//! `VecEnv::step` of 64 xArm6 arms (dt = 1 ms, D = 0.2 s, the paper's
//! sampling), with the 200 inputs in flight observed and without, and with
//! Ẑ observed (a compensator per arm, predict-only), on 1 and 2 threads. `nop bench --gym` measures the same through Python against MuJoCo's
//! rollout (issue #25's goal: ≥ 4× MuJoCo's env-steps/s on 2 cores).

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use nop_core::sim::vec_env::{EnvOptions, VecEnv};
use nop_core::sim::{Sampling, SimConfig};

const ARMS: usize = 64;

fn vec_env(c: &mut Criterion) {
    let model = Arc::new(nop_core::robot::bundled::xarm6());
    let n = model.nv();
    // The default 20 s episode: every 20 000 steps all arms reset once (as in training).
    let config = SimConfig::default();
    let mut group = c.benchmark_group("vec_env");
    for (observed, observe_inputs, observe_prediction) in [("inputs", true, false), ("state", false, false), ("prediction", false, true)] {
        for threads in [1usize, 2] {
            let options = EnvOptions { observe_inputs, observe_prediction, ..EnvOptions::default() };
            let mut env = VecEnv::new(model.clone(), None, &config, &Sampling::paper(), None, &options, ARMS, threads, 0).unwrap();
            let mut obs = vec![0.0; ARMS * env.obs_dim()];
            env.reset(0, 0, &mut obs).unwrap();
            let actions: Vec<f64> = (0..ARMS).flat_map(|i| env.initial_input(i).to_vec()).collect();
            assert_eq!(actions.len(), ARMS * n);
            let (mut rewards, mut terminated, mut truncated) = (vec![0.0; ARMS], vec![false; ARMS], vec![false; ARMS]);
            let name = format!("step/{ARMS}arms/{observed}/threads={threads}");
            group.bench_function(name, |b| b.iter(|| env.step(&actions, &mut obs, &mut rewards, &mut terminated, &mut truncated).unwrap()));
        }
    }
    group.finish();
}

criterion_group!(benches, vec_env);
criterion_main!(benches);
