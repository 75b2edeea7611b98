//! `nop._core.VecArmEnv`: nop-core's `VecEnv` (N delayed arms in one call,
//! in parallel) for `nop.gym`. NumPy in and out, the GIL released around the work.

use std::sync::Mutex;

use nop_core::params::Params;
use nop_core::sim::{EnvOptions, SimConfig, VecEnv};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{Arg, NumEnvs, Threads};
use crate::arrays::{read_array, to_numpy};
use crate::convert::seed as seed_of;
use crate::errors::{shape_error, IntoPyResult};
use crate::params::PyConfig;
use crate::robot::PyRobot;
use crate::sim::PySampling;

/// Observations, rewards, terminations, truncations.
type StepResult<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<bool>>, Bound<'py, PyArray1<bool>>);

/// N delayed arms stepped in one call, in parallel (the core of
/// ``nop.gym.DelayedArmVecEnv`` and ``nop.gym.DelayedArmEnv``): nop's RK4 plant,
/// the delay line, measurements on nop's schedule with nop's noise, and Ẑ from
/// a predict-only compensator per arm. See ``docs/guide/gymnasium.md``.
#[pyclass(name = "VecArmEnv", module = "nop", frozen)]
pub struct PyVecEnv {
    inner: Mutex<VecEnv>,
    num_envs: usize,
    nv: usize,
    obs_dim: usize,
    layout: Vec<(&'static str, usize, usize)>,
    limits: Vec<f64>,
    episode_steps: usize,
    config: SimConfig,
    options: EnvOptions,
    joint_names: Vec<String>,
}

impl PyVecEnv {
    fn with<T: Send>(&self, py: Python<'_>, f: impl FnOnce(&mut VecEnv) -> T + Send) -> T {
        py.detach(|| {
            let mut guard = self.inner.lock().unwrap_or_else(|e| e.into_inner());
            f(&mut guard)
        })
    }

    /// A fresh (N, obs_dim) array for the observations, not zeroed: the core writes every
    /// element of every row (or fails, and the array is dropped unread).
    fn observations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        // SAFETY: float64 has no invalid bit patterns, and the array is returned only after
        // the core has written all of it (`VecEnv::reset` and `step` observe every arm).
        unsafe { PyArray2::<f64>::new(py, [self.num_envs, self.obs_dim], false) }
    }

    fn check_env(&self, py: Python<'_>, i: usize) -> PyResult<()> {
        if i >= self.num_envs {
            return Err(crate::errors::config_error(py, "env", i, &format!("an environment index in 0..{}", self.num_envs)));
        }
        Ok(())
    }
}

#[pymethods]
impl PyVecEnv {
    /// `num_envs` arms of `robot` (default the bundled xArm6; `plant`: a plant
    /// that differs from it, same joints) under `config` (its duration is the
    /// episode), measured on `sampling` (default ``Sampling.paper()``), stepped
    /// by `threads` threads. The other arguments are ``EnvOptions`` fields
    /// (``VecArmEnv.describe_options()``; None: the default). Arms are numbered
    /// from `first_index` (their random streams).
    #[new]
    #[pyo3(signature = (robot=None, config=None, sampling=None, num_envs=NumEnvs(1), threads=Threads(1), residual=None, action_repeat=None, observe_inputs=None, observe_prediction=None, termination_cost=None, plant=None, first_index=0, delay_range=None))]
    #[pyo3(
        text_signature = "(robot=None, config=None, sampling=None, num_envs=1, threads=1, residual=None, action_repeat=None, observe_inputs=None, observe_prediction=None, termination_cost=None, plant=None, first_index=0, delay_range=None)"
    )]
    #[allow(clippy::too_many_arguments)] // the Python signature
    fn new(
        py: Python<'_>,
        robot: Option<Arg<'_, PyRobot>>,
        config: Option<Arg<'_, PyConfig>>,
        sampling: Option<Arg<'_, PySampling>>,
        num_envs: NumEnvs,
        threads: Threads,
        residual: Option<bool>,
        action_repeat: Option<usize>,
        observe_inputs: Option<bool>,
        observe_prediction: Option<bool>,
        termination_cost: Option<f64>,
        plant: Option<PyRef<'_, PyRobot>>,
        first_index: u64,
        delay_range: Option<(f64, f64)>,
    ) -> PyResult<Self> {
        let model = robot.map(|r| r.model.clone()).unwrap_or_else(|| std::sync::Arc::new(nop_core::robot::bundled::xarm6()));
        let plant = plant.map(|p| p.model.clone());
        let config = config.map(|c| c.inner.clone()).unwrap_or_default();
        let sampling = sampling.map(|s| s.inner.clone()).unwrap_or_else(nop_core::sim::Sampling::paper);
        let (NumEnvs(num_envs), Threads(threads)) = (num_envs, threads);
        let d = EnvOptions::default();
        let options = EnvOptions {
            residual: residual.unwrap_or(d.residual),
            action_repeat: action_repeat.unwrap_or(d.action_repeat),
            observe_inputs: observe_inputs.unwrap_or(d.observe_inputs),
            observe_prediction: observe_prediction.unwrap_or(d.observe_prediction),
            termination_cost: termination_cost.unwrap_or(d.termination_cost),
            min_delay: delay_range.map_or(d.min_delay, |r| r.0),
            max_delay: delay_range.map_or(d.max_delay, |r| r.1),
        };
        let joint_names = model.joint_names.clone();
        let inner = py.detach(|| VecEnv::new(model, plant, &config, &sampling, None, &options, num_envs, threads, first_index)).py(py)?;
        Ok(PyVecEnv {
            num_envs,
            nv: inner.nv(),
            obs_dim: inner.obs_dim(),
            layout: inner.layout(),
            limits: inner.torque_limits().to_vec(),
            episode_steps: inner.episode_steps(),
            config,
            options,
            joint_names,
            inner: Mutex::new(inner),
        })
    }

    /// Reset every arm to episode `episode` of `seed`; the first observations (N, obs_dim).
    #[pyo3(signature = (seed, episode=0))]
    fn reset<'py>(&self, py: Python<'py>, seed: &Bound<'py, PyAny>, episode: u64) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let seed = seed_of(py, seed)?;
        let obs = self.observations(py);
        {
            let mut view = obs.readwrite();
            let out = view.as_slice_mut()?;
            self.with(py, |env| env.reset(seed, episode, out)).py(py)?;
        }
        Ok(obs)
    }

    /// One step of every arm under `actions` (N, nv) N·m: (observations (N, obs_dim),
    /// rewards (N,), terminated (N,), truncated (N,)). An arm whose episode ended at
    /// the previous step is reset instead (reward 0, flags False).
    fn step<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<StepResult<'py>> {
        let a = read_array(py, actions, "actions", &[self.nv])?;
        if a.batch != Some(self.num_envs) {
            let got = a.batch.map_or(format!("({},)", self.nv), |b| format!("({b}, {})", self.nv));
            return Err(shape_error(py, "actions", format!("({}, {})", self.num_envs, self.nv), got));
        }
        let obs = self.observations(py);
        let rewards = PyArray1::<f64>::zeros(py, self.num_envs, false);
        let terminated = PyArray1::<bool>::zeros(py, self.num_envs, false);
        let truncated = PyArray1::<bool>::zeros(py, self.num_envs, false);
        {
            let (mut o, mut r, mut te, mut tr) = (obs.readwrite(), rewards.readwrite(), terminated.readwrite(), truncated.readwrite());
            let (o, r, te, tr) = (o.as_slice_mut()?, r.as_slice_mut()?, te.as_slice_mut()?, tr.as_slice_mut()?);
            let values = &a.values;
            self.with(py, |env| env.step(values, o, r, te, tr)).py(py)?;
        }
        Ok((obs, rewards, terminated, truncated))
    }

    /// The true plant state X(t) of every arm (N, 2nv): not observed, for tests and diagnostics.
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let mut out = vec![0.0; self.num_envs * 2 * self.nv];
        self.with(py, |env| env.states(&mut out));
        to_numpy(py, out, &[self.num_envs, 2 * self.nv])
    }

    /// The current time of every arm, s (N,).
    fn times<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let mut out = vec![0.0; self.num_envs];
        self.with(py, |env| env.times(&mut out));
        PyArray1::from_vec(py, out)
    }

    /// Arm `env`'s inputs commanded in its latest step (ticks, nv): what entered the delay line.
    fn commands<'py>(&self, py: Python<'py>, env: usize) -> PyResult<Bound<'py, PyAny>> {
        self.check_env(py, env)?;
        let values = self.with(py, |e| e.commands(env).to_vec());
        let rows = values.len() / self.nv;
        to_numpy(py, values, &[rows, self.nv])
    }

    /// Arm `env`'s input held before t = 0 (nv): the gravity-holding torque at X(0), clipped.
    fn initial_input<'py>(&self, py: Python<'py>, env: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.check_env(py, env)?;
        Ok(PyArray1::from_vec(py, self.with(py, |e| e.initial_input(env).to_vec())))
    }

    /// Arm `env`'s tracking error |X − X_d| now.
    fn tracking_error(&self, py: Python<'_>, env: usize) -> PyResult<f64> {
        self.check_env(py, env)?;
        Ok(self.with(py, |e| e.tracking_error(env)))
    }

    /// Arm `env`'s episode number (its streams are those of first_index + env + episode·2**32).
    fn episode(&self, py: Python<'_>, env: usize) -> PyResult<u64> {
        self.check_env(py, env)?;
        Ok(self.with(py, |e| e.episode(env)))
    }

    /// Why arm `env`'s episode ended early when its plant diverged (time, joint, value); None
    /// otherwise. Kept until the arm resets (its next step).
    fn divergence(&self, py: Python<'_>, env: usize) -> PyResult<Option<String>> {
        self.check_env(py, env)?;
        Ok(self.with(py, |e| e.divergence(env).map(str::to_string)))
    }

    /// Arm `env`'s plant input delay this episode, s (drawn with ``delay_range``; never observed).
    fn plant_delay(&self, py: Python<'_>, env: usize) -> PyResult<f64> {
        self.check_env(py, env)?;
        Ok(self.with(py, |e| e.plant_delay(env)))
    }

    /// Arm `env`'s delay estimate now, s (with ``delay_range`` and Ẑ or the residual; else None).
    fn delay_estimate(&self, py: Python<'_>, env: usize) -> PyResult<Option<f64>> {
        self.check_env(py, env)?;
        Ok(self.with(py, |e| e.delay_estimate(env)))
    }

    /// How the arms' Ẑ was flowed at their ticks since the env was built: a dict of
    /// ``advances_in_lanes``, ``advances_alone``, ``predictions_in_lanes`` and
    /// ``predictions_alone`` (a group's arms with the same work of a tick step it together in
    /// lanes; an arm alone in its work steps alone).
    #[getter]
    fn flow_counts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.with(py, |e| e.flow_counts());
        let d = PyDict::new(py);
        d.set_item("advances_in_lanes", c.advances_in_lanes)?;
        d.set_item("advances_alone", c.advances_alone)?;
        d.set_item("predictions_in_lanes", c.predictions_in_lanes)?;
        d.set_item("predictions_alone", c.predictions_alone)?;
        Ok(d)
    }

    /// Stop the worker threads (joined before it returns); the env then steps
    /// in the caller's thread alone.
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        self.with(py, |e| e.close()).py(py)
    }

    /// Threads per step: the caller and its workers (1 after ``close``).
    #[getter]
    fn threads(&self, py: Python<'_>) -> usize {
        self.with(py, |e| e.threads())
    }

    /// Most bytes a vector env's arms may hold (nop-core's
    /// `nop_core::limits::MAX_ENV_BYTES`), estimated from the sizes before allocation.
    #[classattr]
    #[allow(non_snake_case)]
    fn MAX_ENV_BYTES() -> u128 {
        nop_core::limits::MAX_ENV_BYTES
    }

    /// Environments N.
    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Joints nv.
    #[getter]
    fn nv(&self) -> usize {
        self.nv
    }

    /// Width of one observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The observation's parts: name → (start, stop), in order.
    #[getter]
    fn layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (name, start, len) in &self.layout {
            d.set_item(*name, (*start, start + len))?;
        }
        Ok(d)
    }

    /// The torque limits per joint (nv), N·m: the action's bounds.
    #[getter]
    fn torque_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.limits)
    }

    /// Env steps per episode.
    #[getter]
    fn episode_steps(&self) -> usize {
        self.episode_steps
    }

    /// Column j of q, q̇ and the actions is joint_names[j].
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.joint_names.clone()
    }

    /// The configuration.
    #[getter]
    fn config(&self) -> PyConfig {
        PyConfig { inner: self.config.clone() }
    }

    /// The options, as a dict (``EnvOptions``' fields).
    #[getter]
    fn options<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::convert::to_py(py, &self.options)
    }

    /// Every option with its unit, default and meaning.
    #[staticmethod]
    fn describe_options() -> String {
        EnvOptions::describe()
    }

    fn __repr__(&self) -> String {
        format!(
            "VecArmEnv(num_envs={}, nv={}, obs_dim={}, dt={}, delay={}, episode_steps={})",
            self.num_envs, self.nv, self.obs_dim, self.config.dt, self.config.delay, self.episode_steps
        )
    }
}
