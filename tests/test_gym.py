"""nop.adapters.gym: the Gymnasium environments of the delayed arm, single and vectorised (Rust)."""

from __future__ import annotations

import numpy as np
import pytest

import nop

gym = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import nop.adapters.gym as G  # noqa: E402

SHORT = nop.Config(duration=0.3)


def _policy_actions(seed: int, steps: int, num: int, nv: int = 6) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.2, 0.2, size=(steps, num, nv))


# check_env's advice (a normalised action box, finite observation bounds, the raw env) is not
# a failure: the torques are in N·m and the observation is unbounded by design.
@pytest.mark.filterwarnings("ignore:.*WARN")
def test_check_env_passes_on_the_env_the_wrapper_and_the_registered_id():
    check_env(G.DelayedArmEnv(config=SHORT), skip_render_check=True)
    check_env(G.DelayedArmEnv(config=SHORT, action="residual", observe_inputs=False, action_repeat=5), skip_render_check=True)
    check_env(G.PredictedState(G.DelayedArmEnv(config=SHORT)), skip_render_check=True)
    env = gym.make(G.ENV_ID, config=SHORT)
    assert isinstance(env.unwrapped, G.DelayedArmEnv)
    check_env(env.unwrapped, skip_render_check=True)
    envs = gym.make_vec(G.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", config=SHORT)
    assert isinstance(envs, G.DelayedArmVecEnv) and envs.observation_space.shape == (3, envs.core.obs_dim)


def test_observation_layout_and_spaces():
    env = G.DelayedArmEnv(config=SHORT)
    n, d = 6, 200
    assert env.layout == {"measurement": (0, 12), "age": (12, 13), "desired": (13, 31), "inputs": (31, 31 + d * n)}
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float64 and obs in env.observation_space
    # At t = 0 the line holds the gravity-holding torque; the measurement is fresh.
    line = obs[31:].reshape(d, n)
    np.testing.assert_array_equal(line, np.tile(info["initial_input"], (d, 1)))
    assert obs[12] == 0.0
    np.testing.assert_array_equal(env.action_space.high, np.full(n, 60.0))
    # After a step the line has moved by one input (the clipped action is the newest).
    obs, *_ = env.step(np.full(n, 100.0))
    np.testing.assert_array_equal(obs[31:].reshape(d, n)[-1], np.full(n, 60.0))
    assert obs[12] == pytest.approx(0.001)


def test_seeded_resets_are_deterministic_and_reset_moves_to_the_next_episode():
    env = G.PredictedState(G.DelayedArmEnv(config=SHORT))
    actions = _policy_actions(1, 100, 1)[:, 0]

    def run(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            out.append(env.step(a)[0])
        return np.array(out)

    a, b = run(7), run(7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run(8))
    first, _ = env.reset(seed=7)
    second, _ = env.reset()
    np.testing.assert_array_equal(first, a[0])
    assert not np.array_equal(first, second)  # episode 1 of seed 7: other initial state and noise


def test_bad_actions_are_value_errors_and_change_nothing():
    env = G.DelayedArmEnv(config=SHORT)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(6))
    obs, _ = env.reset(seed=0)
    for bad, kind in ((np.zeros(5), nop.ShapeError), (np.zeros((1, 6)), nop.ShapeError), ("x", nop.ShapeError)):
        with pytest.raises(kind) as e:
            env.step(bad)
        assert isinstance(e.value, ValueError)
    for bad in (np.array([0, 0, np.nan, 0, 0, 0]), np.full(6, np.inf)):
        with pytest.raises(nop.InputError, match="action"):
            env.step(bad)
    # Nothing changed: the next step is the first one.
    after, *_ = env.step(np.zeros(6))
    ref = G.DelayedArmEnv(config=SHORT)
    ref.reset(seed=0)
    np.testing.assert_array_equal(after, ref.step(np.zeros(6))[0])
    envs = G.DelayedArmVecEnv(2, config=SHORT)
    envs.reset(seed=0)
    with pytest.raises(nop.ShapeError):
        envs.step(np.zeros(6))
    with pytest.raises(nop.InputError):
        envs.step(np.array([[0.0] * 6, [0.0] * 5 + [np.nan]]))
    with pytest.raises(nop.ShapeError):
        envs.core.step(np.zeros((3, 6)))  # the binding checks too
    with pytest.raises(nop.InputError):
        envs.core.step(np.full((2, 6), np.nan))


def test_nan_from_the_plant_terminates_the_episode_with_its_reason_and_time():
    # q̇(0) of 1e200: the first RK4 step overflows (max_velocity above it, no prediction to stop first).
    config = nop.Config(duration=0.3, initial_state_range=1e200, max_velocity=1e300)
    env = G.DelayedArmEnv(config=config)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.zeros(6))
    assert terminated and not truncated and np.isfinite(obs).all()
    assert "env 0: the plant's q of joint 'joint1' is NaN" in info["divergence"] and "t = 0.0010 s" in info["divergence"]
    assert reward == pytest.approx(-10.0 * 300)  # the termination cost of every tick left, this one included
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(6))


def test_one_diverged_arm_ends_alone_and_the_others_step_on():
    """Issue 40: one arm's NaN used to raise from every later step and lose every arm's transition."""
    # Initial speeds of up to 1000 rad/s (max_velocity above them): arm 6 of seed 0 overflows first, at the 4th step.
    config = nop.Config(duration=0.3, initial_state_range=1e3, max_velocity=1e300)
    envs = G.DelayedArmVecEnv(8, config=config, threads=2, observe_prediction=False)
    envs.reset(seed=0)
    for _ in range(3):
        obs, rewards, terminated, truncated, info = envs.step(np.zeros((8, 6)))
        assert not terminated.any() and not info
    obs, rewards, terminated, truncated, info = envs.step(np.zeros((8, 6)))
    assert terminated.tolist() == [i == 6 for i in range(8)] and np.isfinite(obs).all() and np.isfinite(rewards).all()
    assert info["_divergence"].tolist() == terminated.tolist() and "env 6: the plant's" in info["divergence"][6]
    obs, rewards, terminated, truncated, info = envs.step(np.zeros((8, 6)))  # arm 6 auto-resets, the others step
    assert rewards[6] == 0 and np.isfinite(envs.states()[6]).all() and envs.core.episode(6) == 1
    assert all(envs.core.episode(i) == 0 for i in range(8) if i != 6)


def test_too_fast_an_arm_terminates_with_the_cost_of_the_ticks_left():
    env = G.DelayedArmEnv(config=nop.Config(duration=0.5, delay=0.01, max_velocity=5.0))
    env.reset(seed=0)
    total, k = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(np.full(6, 60.0))
        k += 1
        total += reward
        if terminated or truncated:
            break
    assert terminated and not truncated and k < 500
    assert np.abs(info["state"][6:]).max() > 5.0
    assert reward < -10.0 * (500 - k)


def test_truncation_at_the_duration_and_action_repeat():
    env = G.DelayedArmEnv(config=nop.Config(duration=0.05), action_repeat=7)
    env.reset(seed=0)
    flags = [env.step(np.zeros(6))[2:4] for _ in range(8)]
    assert flags[:7] == [(False, False)] * 7 and flags[7] == (False, True)  # ⌈50 / 7⌉ = 8 steps
    assert env.core.episode_steps == 8 and env.core.times()[0] == pytest.approx(0.05)


def test_scripted_computed_torque_on_the_predicted_state_reproduces_simulate_bit_for_bit():
    config = nop.Config(duration=1.0)
    r = nop.simulate(predictor="numerical", config=config, seed=3)
    env = G.PredictedState(G.DelayedArmEnv(config=config))
    obs, info = env.reset(seed=3)
    lo, hi = env.base.layout["desired"]
    errors, states = [], [info["state"]]
    truncated = False
    while not truncated:
        u = G.computed_torque(env.base.robot, config, obs[-12:], obs[lo:hi])
        obs, reward, terminated, truncated, info = env.step(u)
        assert not terminated
        errors.append(-reward)
        states.append(info["state"])
    np.testing.assert_array_equal(np.array(states[:-1]), r.x)
    np.testing.assert_array_equal(np.array(errors[:-1]), r.tracking_error[1:])
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    assert rms(errors[:-1]) == rms(r.tracking_error[1:])
    # The residual action mode with zero corrections is the same loop, Ẑ computed in Rust.
    envs = G.DelayedArmVecEnv(2, config=config, action="residual")
    obs, _ = envs.reset(seed=3)
    zs = [obs[0, -12:]]
    for _ in range(999):
        obs, rewards, *_ = envs.step(np.zeros((2, 6)))
        zs.append(obs[0, -12:])
    np.testing.assert_array_equal(np.array(zs), r.z)


def test_vector_env_equals_single_envs_through_auto_reset_on_any_number_of_threads():
    config = nop.Config(duration=0.04)  # 40 steps: the run below crosses two episode ends
    num, steps = 3, 90
    actions = _policy_actions(2, steps, num)
    runs = {}
    for threads in (1, 2):
        envs = G.DelayedArmVecEnv(num, config=config, threads=threads)
        obs0, _ = envs.reset(seed=11)
        out = [(obs0, np.zeros(num), np.zeros(num, bool), np.zeros(num, bool))]
        for a in actions:
            o, r, te, tr, _ = envs.step(a)
            out.append((o, r, te, tr))
        runs[threads] = out
    for a, b in zip(runs[1], runs[2]):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    for i in range(num):
        env = G.DelayedArmEnv(config=config, observe_prediction=True, env_index=i)
        obs, _ = env.reset(seed=11)
        np.testing.assert_array_equal(obs, runs[2][0][0][i])
        done = False
        for k, a in enumerate(actions, start=1):
            if done:  # the vector env's next-step auto-reset
                obs, r, te, tr = env.reset()[0], 0.0, False, False
            else:
                obs, r, te, tr, _ = env.step(a[i])
            done = te or tr
            vo, vr, vte, vtr = runs[2][k]
            np.testing.assert_array_equal(obs, vo[i])
            assert (r, te, tr) == (vr[i], vte[i], vtr[i])
    assert runs[1][40][3].all() and runs[1][81][3].all()  # truncated at both episode ends


def test_prediction_wrapper_matches_the_rust_side_prediction():
    config = nop.Config(duration=0.3)
    actions = _policy_actions(4, 299, 1)[:, 0]
    wrapped = G.PredictedState(G.DelayedArmEnv(config=config))
    inner = G.DelayedArmEnv(config=config, observe_prediction=True)
    a, _ = wrapped.reset(seed=5)
    b, _ = inner.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    for u in actions:
        np.testing.assert_array_equal(wrapped.step(u)[0], inner.step(u)[0])


def test_gym_bench_runs_both_engines_and_records_what_it_ran(tmp_path):
    pytest.importorskip("mujoco")
    from nop import cli

    assert cli.main(["bench", "--gym", "--quick", "--gym-envs", "2", "--threads", "1", "--out", str(tmp_path / "b")]) == 0
    import json

    r = json.loads((tmp_path / "b" / "gym.json").read_text())
    assert r["num_envs"] == 2 and r["threads"] == 1 and r["mujoco"]["finite"]
    assert set(r["ratio_vs_mujoco"]) == set(r["nop"]) and all(v > 0 for v in r["ratio_vs_mujoco"].values())
    assert all(v["episodes_ended"] == 0 for v in r["nop"].values())
    # The two arms with Ẑ advance it together in lanes between their measurements.
    counts = {name: v["flow_counts"] for name, v in r["nop"].items()}
    assert all((c["advances_in_lanes"] > 0) == ("Ẑ" in name) for name, c in counts.items()), counts
    assert set(r["goals"]) <= set(r["nop"])
    assert r["provenance"]["nop_version"] and r["config"]["dt"] == 0.001


def test_a_diverging_prediction_terminates_and_the_next_step_resets_that_arm():
    config = nop.Config(duration=0.5)
    envs = G.DelayedArmVecEnv(2, config=config)
    envs.reset(seed=1)
    actions = np.zeros((2, 6))
    actions[0] = 60.0  # arm 0 spins up; Ẑ, D ahead, crosses max_velocity first
    steps = 0
    while steps < 400:
        obs, rewards, terminated, truncated, _ = envs.step(actions)
        steps += 1
        if terminated[0]:
            break
    assert terminated[0] and not terminated[1] and steps < 100
    assert rewards[0] < -10.0 * (500 - steps)
    assert envs.core.divergence(0).startswith("env 0: ") and "max_velocity" in envs.core.divergence(0)
    assert envs.core.divergence(1) is None
    obs, rewards, terminated, truncated, _ = envs.step(actions)
    single = G.DelayedArmEnv(config=config, observe_prediction=True)
    single.reset(seed=1)
    first, _ = single.reset()  # episode 1
    np.testing.assert_array_equal(obs[0], first)
    assert rewards[0] == 0.0 and not terminated[0] and not truncated[0] and envs.core.episode(0) == 1


def test_an_episode_whose_first_prediction_diverges_is_reported_not_reset_unseen():
    # Stiff joint friction on the light wrist: the default 20 ms predictor's first Ẑ diverges.
    stiff = nop.Robot.xarm6().with_joint_friction(damping=1.0)
    envs = G.DelayedArmVecEnv(2, robot=stiff, duration=0.5)
    envs.reset(seed=0)
    actions = np.zeros((2, 6))
    obs, rewards, terminated, truncated, info = envs.step(actions)
    assert terminated.all() and not truncated.any() and (rewards <= -10.0 * 500).all()
    assert all("first measurement diverged" in r and "predictor_step" in r for r in info["divergence"]), info
    assert np.isfinite(obs).all()
    # Then the next episode starts (and ends the same way at the step after).
    obs, rewards, terminated, truncated, _ = envs.step(actions)
    assert not terminated.any() and (rewards == 0.0).all() and envs.core.episode(0) == 1
    assert envs.step(actions)[2].all()


def test_randomised_delays_are_drawn_per_arm_and_episode_and_estimated():
    env = G.DelayedArmVecEnv(num_envs=4, threads=2, duration=2.0, action="residual", delay_range=(0.15, 0.25))
    obs, _ = env.reset(seed=5)
    first = obs.copy()
    assert np.isfinite(obs).all()
    delays = [env.core.plant_delay(i) for i in range(4)]
    assert all(0.15 <= d <= 0.25 for d in delays) and len(set(delays)) > 1, delays
    for _ in range(1500):
        obs, reward, terminated, truncated, _ = env.step(np.zeros((4, env.nv)))
        assert not terminated.any()
    for i, d in enumerate(delays):
        assert abs(env.core.delay_estimate(i) - d) < 0.01
    # A single env of the same index and seed draws the same delay and sees the same observations.
    single = G.DelayedArmEnv(duration=2.0, action="residual", delay_range=(0.15, 0.25), env_index=2, observe_prediction=True)
    o1, _ = single.reset(seed=5)
    assert single.core.plant_delay(0) == delays[2] and np.array_equal(o1, first[2])
    with pytest.raises(nop.errors.ConfigError) as e:
        G.DelayedArmEnv(delay_range=(0.3, 0.1))
    assert e.value.field == "delay_range"


def test_the_default_env_observes_the_20_ms_prediction_on_one_thread_per_core() -> None:
    """Issue 42: the vector env as gym.make_vec makes it is the fast one: Ẑ at
    DEFAULT_PREDICTION_STEP without a config, threads one per core (at most one per four arms);
    a config of the user's keeps its own step, and a one-arm env on one thread is arm 0 bit for bit."""
    import os

    from nop.adapters.gym import DEFAULT_PREDICTION_STEP, DelayedArmVecEnv, default_threads

    vec = DelayedArmVecEnv(8)
    assert vec.config.predictor_step == DEFAULT_PREDICTION_STEP
    assert vec.core.threads == default_threads(8) == min(os.cpu_count() or 1, 2)
    assert default_threads(1) == 1 and DelayedArmVecEnv(4, config=nop.Config()).config.predictor_step == 0.0
    single = DelayedArmVecEnv(1, threads=1)  # arm 0 alone, on one thread
    obs, _ = vec.reset(seed=3)
    one, _ = single.reset(seed=3)
    np.testing.assert_array_equal(obs[:1], one)
    action = np.tile(single.core.initial_input(0), (8, 1))
    for _ in range(5):
        obs, *_ = vec.step(action)
        one, *_ = single.step(action[:1])
    np.testing.assert_array_equal(obs[:1], one)
    assert single.layout["prediction"][1] > 0
    vec.close()
