"""Gymnasium environments of nop's delayed arm (``pip install gymnasium``).

``DelayedArmEnv`` is one arm, ``DelayedArmVecEnv`` N of them stepped in one Rust call, in
parallel (``nop._core.VecArmEnv``: nop-core's ``sim::vec_env``), and ``PredictedState``
appends nop's prediction Ẑ(t) ≈ X(t + D) from a ``nop.Compensator`` in predict-only mode.
Importing this module registers ``nop/DelayedArm-v0``::

    import gymnasium as gym
    import nop.adapters.gym

    env = gym.make("nop/DelayedArm-v0", config=nop.Config(duration=2.0))
    envs = gym.make_vec("nop/DelayedArm-v0", num_envs=64, vectorization_mode="vector_entry_point", threads=2)

**The loop.** One step is ``action_repeat`` ticks of ``config.dt``. The action is the joint
torque (N·m, clipped at the torque limits), or with ``action="residual"`` a correction added to
nop's computed torque κ(Ẑ, t + D) (the sum clipped). It enters the delay line and reaches nop's
RK4 plant D later; the plant is measured on ``sampling`` (default ``Sampling.paper()``) with the
config's Gaussian noise. With ``action="residual"`` and zero actions an episode is
``nop.simulate(predictor="numerical")`` of the same seed, bit for bit.

**Observation** (float64; ``env.layout`` names the slices): the latest measurement [q, q̇], its
age (s), the desired [q_d, q̇_d, q̈_d] at t + D (when the input sent now acts), the inputs still
in flight (the delay line, oldest first, D/dt × nv: with the measurement's age, what makes the
delayed problem Markov; ``observe_inputs=False`` leaves them out) and, with
``observe_prediction`` (the vector env's default) or the ``PredictedState`` wrapper, Ẑ.

**Reward** −|X − X_d| over q and q̇ after each tick (``SimResult.tracking_error``), summed over
the step. **Termination**: the plant's or Ẑ's |q̇| beyond ``config.max_velocity``; the reward
then also loses ``termination_cost`` (default 10) per tick left in the episode. A non-finite
plant state raises ``nop.DivergenceError``. **Truncation** at ``config.duration``. Bad actions
(shape, non-finite) raise ``nop.ShapeError`` / ``nop.InputError``, both ``ValueError``.

**Seeds.** Episode e of arm i draws nop's streams (seed, env_index + i + e·2**32): episode 0 of
a single env with ``env_index=i`` is arm i of a vector env of the same seed, and arm 0's first
episode is ``nop.simulate``'s loop for that seed. ``reset(seed=s)`` starts episode 0;
``reset()`` the next one. The vector env auto-resets in Gymnasium's next-step mode.
"""

from __future__ import annotations

import os
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from nop import _core
from nop.config import Config, override
from nop.errors import DivergenceError, InputError, config_error, shape_error

Robot = _core.Robot
Sampling = _core.Sampling
ACTIONS = ("torque", "residual")
ENV_ID = "nop/DelayedArm-v0"


def _input_error(what: str, detail: str) -> InputError:
    error = InputError(f"input error: {what}: {detail}")
    error.what, error.detail = what, detail  # type: ignore[attr-defined]
    return error


def _action(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """`value` as float64 of `shape` with finite entries, else ShapeError / InputError (ValueErrors).
    Real numbers only: complex, object and boolean arrays are an InputError, text a ShapeError (never cast)."""
    try:
        raw = np.asarray(value)
        if raw.dtype.kind in "US":
            raise shape_error(what, f"{shape} real numbers", f"text ({raw.dtype})")
        if raw.dtype.kind not in "iuf":
            raise _input_error(what, f"real numbers (a float or integer array), got dtype {raw.dtype}")
        a = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as e:
        if isinstance(e, InputError):
            raise
        raise shape_error(what, f"{shape} real numbers", str(e)) from e
    if a.shape != shape:
        raise shape_error(what, str(shape), str(a.shape))
    if not np.all(np.isfinite(a)):
        i = np.unravel_index(int(np.flatnonzero(~np.isfinite(a))[0]), shape)
        raise _input_error(what, f"index {tuple(int(j) for j in i)} is {a[i]}, expected a finite number")
    return a


def _render_mode(value: Any) -> None:
    """nop's envs draw nothing: ``render_mode`` None, else a ConfigError at construction."""
    if value is not None:
        raise config_error(
            "render_mode",
            value,
            "None: nop's envs render nothing (metadata['render_modes'] is []); plot env.states() or info['state'] yourself",
        )


def _reset_options(options: Any) -> None:
    """nop's envs take no reset options: a key is a ConfigError naming it (never ignored)."""
    if options is None:
        return
    if not isinstance(options, dict):
        raise config_error("options", repr(options), "None or a dict: nop's envs take no reset options (seed= only)")
    for key in options:
        raise config_error(f"options[{key!r}]", repr(options[key]), "no such reset option: nop's envs take none (seed= only)")


def _not_copied(env: object) -> TypeError:
    return TypeError(
        f"{type(env).__name__} cannot be pickled or copied: its arms live in nop's Rust core (with its worker "
        "threads). Build another with the same arguments (or pass a factory, as gymnasium's AsyncVectorEnv does) "
        "and reset(seed=...) it: the same seed gives the same episodes"
    )


DEFAULT_PREDICTION_STEP = 0.02
"""The RK4 step of the Ẑ the envs observe (and the residual's κ acts on) when no ``config`` is
given, s: at D = 0.2 s its closed-loop tracking equals the exact predictor's (the paper's
experiment, docs/results/pareto.md) at about a tenth of the cost. A given ``config`` keeps its own
``predictor_step`` (0: the exact predictor)."""


def default_threads(num_envs: int) -> int:
    """The vector env's default threads: one per core, at most one per group of four arms
    (the arms step four at a time)."""
    return max(1, min(os.cpu_count() or 1, -(-int(num_envs) // 4) if isinstance(num_envs, int) and num_envs > 0 else 1))


def _parts(
    robot: Robot | None,
    urdf: str | os.PathLike[str] | None,
    config: Config | None,
    delay: float | None,
    noise_std: float | tuple[float, float] | None,
    duration: float | None,
    action: str,
) -> tuple[Robot, Config]:
    if urdf is not None:
        if robot is not None:
            raise config_error("urdf", str(urdf), "either robot= or urdf=, not both")
        robot = Robot.from_urdf(urdf)
    robot = robot or Robot.xarm6()
    if config is None:
        config = Config().for_robot(robot).replace(predictor_step=DEFAULT_PREDICTION_STEP)
    config = override(config, noise_std=noise_std, duration=duration, delay=delay)
    if action not in ACTIONS:
        raise config_error("action", action, f"one of {', '.join(map(repr, ACTIONS))}")
    return robot, config


class DelayedArmEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """One delayed arm (``nop/DelayedArm-v0``); see the module doc.

    Args:
        robot: nop's model (default the bundled xArm6); ``urdf``: a file to load it from instead.
        config: dt, delay D, duration (the episode), gains, torque clip, noise, max_velocity
            (default ``Config().for_robot(robot)`` with ``predictor_step`` `DEFAULT_PREDICTION_STEP`
            for Ẑ); ``delay``, ``noise_std``
            and ``duration`` override its fields.
        sampling: when measurements arrive (default ``Sampling.paper()``).
        action: "torque" (the action is the torque) or "residual" (a correction of nop's
            computed torque on Ẑ).
        action_repeat: ticks per step, the action held.
        observe_inputs: observe the delay line; observe_prediction: observe Ẑ (Rust side).
        termination_cost: reward lost per tick left at termination.
        plant: a robot that differs from the model (same joints) to integrate instead.
        env_index: the arm's stream index (arm i of a vector env has env_index i).
        delay_range: randomised delays (lo, hi) s: the plant draws its input delay per episode
            uniformly from the whole ticks of the range (from the episode's seed and index,
            as Isaac Lab's ``DelayedPDActuator`` and mjlab's delays do), never told; Ẑ and the
            residual's κ come from the compensator estimating it within the range
            (``config.delay`` its first guess). The observed inputs are the longest delay's
            window, a shorter line padded with its newest input.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(  # noqa: PLR0913 — Gymnasium's env constructor: every option a keyword, as gymnasium.make passes them
        self,
        robot: Robot | None = None,
        config: Config | None = None,
        sampling: Sampling | None = None,
        *,
        urdf: str | os.PathLike[str] | None = None,
        delay: float | None = None,
        noise_std: float | tuple[float, float] | None = None,
        duration: float | None = None,
        action: str = "torque",
        action_repeat: int = 1,
        observe_inputs: bool = True,
        observe_prediction: bool = False,
        termination_cost: float | None = None,
        plant: Robot | None = None,
        env_index: int = 0,
        render_mode: str | None = None,
        delay_range: tuple[float, float] | None = None,
    ) -> None:
        _render_mode(render_mode)
        self.robot, self.config = _parts(robot, urdf, config, delay, noise_std, duration, action)
        self.sampling = sampling or Sampling.paper()
        self.action_mode = action
        self.core = _core.VecArmEnv(
            self.robot,
            self.config,
            self.sampling,
            num_envs=1,
            threads=1,
            residual=action == "residual",
            action_repeat=action_repeat,
            observe_inputs=observe_inputs,
            observe_prediction=observe_prediction,
            termination_cost=termination_cost,
            plant=plant,
            first_index=env_index,
            delay_range=delay_range,
        )
        self.nv = self.core.nv
        self.layout: dict[str, tuple[int, int]] = dict(self.core.layout)
        self.action_repeat = int(action_repeat)
        limits = np.asarray(self.core.torque_limits, dtype=np.float64)
        self.action_space = spaces.Box(-limits, limits, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.core.obs_dim,), dtype=np.float64)
        self.render_mode = render_mode
        self._seed: int | None = None
        self._episode = 0
        self._done: bool | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        _reset_options(options)
        super().reset(seed=seed)
        if seed is not None:
            self._seed, self._episode = int(seed), 0
        elif self._seed is None:
            self._seed, self._episode = int(self.np_random.integers(2**63)), 0
        else:
            self._episode += 1
        obs = self.core.reset(self._seed, self._episode)[0]
        self._done = False
        info = self._info()
        info["initial_input"] = self.core.initial_input(0)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._done is None or self._done:
            raise gymnasium.error.ResetNeeded("call reset() before step(): " + ("first" if self._done is None else "the episode has ended"))
        a = _action(action, (self.nv,), "action")
        try:
            obs, reward, terminated, truncated = self.core.step(a[None])
        except DivergenceError:
            self._done = True
            raise
        self._done = bool(terminated[0] or truncated[0])
        info = self._info()
        info["commands"] = self.core.commands(0)
        divergence = self.core.divergence(0)
        if divergence is not None:
            info["divergence"] = divergence
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def _info(self) -> dict[str, Any]:
        return {"t": float(self.core.times()[0]), "tracking_error": self.core.tracking_error(0), "state": self.core.states()[0]}

    def __reduce_ex__(self, protocol: Any) -> Any:
        raise _not_copied(self)

    def __repr__(self) -> str:
        return f"DelayedArmEnv({self.robot.name}, nv={self.nv}, delay={self.config.delay:g}, action={self.action_mode!r})"


class PredictedState(gymnasium.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Appends Ẑ(t) ≈ X(t + D) to a ``DelayedArmEnv``'s observation (2nv more values), from a
    ``nop.Compensator`` in predict-only mode fed what the env reports: the latest measurement
    and its age (``measure``, replayed when it was taken within the step) and the inputs
    commanded (``record``). ``predictor``, ``model``, ``guard``, ``threads``: as
    ``nop.Compensator`` (any nop predictor, neural ones included). A diverged prediction
    terminates the episode (``info["prediction_diverged"]``; Ẑ is then zeros)."""

    def __init__(
        self,
        env: gymnasium.Env[np.ndarray, np.ndarray],
        predictor: str = "numerical",
        model: str | os.PathLike[str] | None = None,
        guard: bool | None = None,
        threads: int = 1,
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, DelayedArmEnv):
            raise config_error("env", type(base).__name__, "a nop.adapters.gym.DelayedArmEnv (possibly wrapped)")
        self.base = base
        self.predictor, self.model, self.guard, self.threads = predictor, model, guard, threads
        inner = base.observation_space
        assert isinstance(inner, spaces.Box)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(inner.shape[0] + 2 * base.nv,), dtype=np.float64)
        self.compensator: Any = None
        self._tick = 0
        self._measured: int | None = None
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        b = self.base
        self.compensator = _core.Compensator(
            b.robot,
            b.config,
            predictor=self.predictor,
            model=self.model,
            threads=self.threads,
            guard=self.guard,
            max_measurement_age=b.action_repeat * b.config.dt,
            time_calls=False,
            initial_input=info["initial_input"],
        )
        self._tick, self._measured = 0, None
        z, diverged = self._predict(obs)
        self._done = diverged
        return np.concatenate([obs, z]), info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._done:
            raise gymnasium.error.ResetNeeded("call reset() before step(): the episode has ended (or not begun)")
        obs, reward, terminated, truncated, info = self.env.step(action)
        dt = self.base.config.dt
        try:
            for u in info["commands"]:
                self.compensator.record(self._tick * dt, u)
                self._tick += 1
            z, diverged = self._predict(obs)
        except DivergenceError:  # Ẑ diverged within the step (action_repeat > 1)
            z, diverged = np.zeros(2 * self.base.nv), True
        if diverged:
            terminated = True
            info["prediction_diverged"] = True
        self._done = bool(terminated or truncated)
        return np.concatenate([obs, z]), reward, terminated, truncated, info

    def _predict(self, obs: np.ndarray) -> tuple[np.ndarray, bool]:
        n, dt = self.base.nv, self.base.config.dt
        start = self.base.layout["age"][0]
        taken = self._tick - int(round(float(obs[start]) / dt))
        try:
            if self._measured is None or taken > self._measured:
                self.compensator.measure(taken * dt, obs[: 2 * n])
                self._measured = taken
            return np.asarray(self.compensator.predict(self._tick * dt)), False
        except DivergenceError:
            return np.zeros(2 * n), True


class DelayedArmVecEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` delayed arms stepped in one Rust call on ``threads`` threads (no Python per
    arm; default `default_threads`: one per core, at most one per four arms); arm i is
    ``DelayedArmEnv(..., env_index=i)``. Ẑ is observed by default (``observe_prediction``, from
    a predict-only compensator per arm in Rust, at `DEFAULT_PREDICTION_STEP` without a
    ``config``). Auto-reset: Gymnasium's next-step mode. Other arguments as ``DelayedArmEnv``."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(  # noqa: PLR0913 — Gymnasium's vector env constructor: every option a keyword, as gymnasium.make_vec passes them
        self,
        num_envs: int = 1,
        robot: Robot | None = None,
        config: Config | None = None,
        sampling: Sampling | None = None,
        *,
        threads: int | None = None,
        urdf: str | os.PathLike[str] | None = None,
        delay: float | None = None,
        noise_std: float | tuple[float, float] | None = None,
        duration: float | None = None,
        action: str = "torque",
        action_repeat: int = 1,
        observe_inputs: bool = True,
        observe_prediction: bool = True,
        termination_cost: float | None = None,
        plant: Robot | None = None,
        render_mode: str | None = None,
        delay_range: tuple[float, float] | None = None,
    ) -> None:
        _render_mode(render_mode)
        self.robot, self.config = _parts(robot, urdf, config, delay, noise_std, duration, action)
        self.sampling = sampling or Sampling.paper()
        self.action_mode = action
        self.core = _core.VecArmEnv(
            self.robot,
            self.config,
            self.sampling,
            num_envs=num_envs,
            threads=default_threads(num_envs) if threads is None else threads,
            residual=action == "residual",
            action_repeat=action_repeat,
            observe_inputs=observe_inputs,
            observe_prediction=observe_prediction,
            termination_cost=termination_cost,
            plant=plant,
            delay_range=delay_range,
        )
        self.num_envs = self.core.num_envs
        self.nv = self.core.nv
        self.layout: dict[str, tuple[int, int]] = dict(self.core.layout)
        limits = np.asarray(self.core.torque_limits, dtype=np.float64)
        self.single_action_space = spaces.Box(-limits, limits, dtype=np.float64)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(self.core.obs_dim,), dtype=np.float64)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.render_mode = render_mode
        self._seed: int | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise config_error("seed", seed, "one integer for all arms (arm i draws from (seed, i))")
        _reset_options(options)
        if self.closed:
            raise gymnasium.error.ClosedEnvironmentError("the env is closed: build another")
        super().reset(seed=seed)
        if seed is not None:
            self._seed, episode = int(seed), 0
        elif self._seed is None:
            self._seed, episode = int(self.np_random.integers(2**63)), 0
        else:
            episode = 1 + max(self.core.episode(i) for i in range(self.num_envs))
        return self.core.reset(self._seed, episode), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self.closed:
            raise gymnasium.error.ClosedEnvironmentError("the env is closed: build another")
        if self._seed is None:
            raise gymnasium.error.ResetNeeded("call reset() before step(): first")
        a = _action(actions, (self.num_envs, self.nv), "actions")
        obs, rewards, terminated, truncated = self.core.step(a)
        info: dict[str, Any] = {}
        reasons = [self.core.divergence(int(i)) for i in np.flatnonzero(terminated)]
        if any(r is not None for r in reasons):
            # Gymnasium's vector info: the values per arm and a mask of the arms that have one.
            divergence = np.full(self.num_envs, None, dtype=object)
            divergence[np.flatnonzero(terminated)] = reasons
            info["divergence"], info["_divergence"] = divergence, np.array([r is not None for r in divergence])
        return obs, rewards, terminated, truncated, info

    def states(self) -> np.ndarray:
        """The true plant states (num_envs, 2nv): not observed, for tests and diagnostics."""
        return np.asarray(self.core.states())

    def render(self) -> None:
        """Nothing to draw (``render_mode`` is None: another is refused at construction)."""
        return None

    def close_extras(self, **kwargs: Any) -> None:
        """Stop and join the worker threads (``close()``); the env is unusable after it."""
        self.core.close()

    def __reduce_ex__(self, protocol: Any) -> Any:
        raise _not_copied(self)

    def __repr__(self) -> str:
        return f"DelayedArmVecEnv({self.robot.name}, num_envs={self.num_envs}, delay={self.config.delay:g}, action={self.action_mode!r})"


def computed_torque(robot: Robot, config: Config, z: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """nop's controller κ on a state ``z`` = [q, q̇] against ``desired`` = [q_d, q̇_d, q̈_d]
    (the observation's ``desired`` slice: the reference at t + D), clipped at the torque limits,
    nop's controller itself (``Robot.computed_torque``; a scripted policy that acts on Ẑ)."""
    return np.asarray(robot.computed_torque(config, np.asarray(z, dtype=np.float64), np.asarray(desired, dtype=np.float64)))


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="nop.adapters.gym:DelayedArmEnv", vector_entry_point="nop.adapters.gym:DelayedArmVecEnv")

__all__ = ["DelayedArmEnv", "DelayedArmVecEnv", "PredictedState", "computed_torque", "ENV_ID", "ACTIONS"]
