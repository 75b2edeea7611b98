"""Stable-Baselines3 takes nop's envs: check_env passes on nop/DelayedArm-v0, the SB3 VecEnv
over the vector env gives the Gymnasium vector env's episodes with SB3's same-step resets, PPO
trains on both for a few thousand steps, and examples/sb3_train.py runs."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("gymnasium")

import gymnasium  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

import nop  # noqa: E402
import nop.adapters.gym as G  # noqa: E402
from nop.adapters.sb3 import DelayedArmSB3VecEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def test_check_env_passes_on_the_registered_env() -> None:
    env = gymnasium.make("nop/DelayedArm-v0")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True, skip_render_check=True)
    # Only SB3's two recommendations (an action box in [-1, 1], float32): the example and the
    # SB3 VecEnv's `scale` give that box; nothing about the API.
    messages = sorted(str(w.message).split(" ")[1] for w in caught if issubclass(w.category, UserWarning))
    assert all("symmetric and normalized Box" in str(w.message) or "float32" in str(w.message) for w in caught), messages
    residual = gymnasium.make("nop/DelayedArm-v0", action="residual", action_repeat=10, observe_inputs=False, observe_prediction=True)
    check_env(residual, warn=False, skip_render_check=True)


def _vec(**kwargs):
    options = {"num_envs": 3, "config": nop.Config(duration=0.05), "action": "residual", "action_repeat": 10, "observe_inputs": False}
    return G.DelayedArmVecEnv(**{**options, **kwargs})


def test_the_sb3_vecenv_gives_the_gymnasium_episodes_reset_in_the_same_step() -> None:
    # Episodes of 5 steps; two episodes of the same actions through both. Gymnasium resets an ended
    # arm at the next step (its action ignored), SB3's VecEnv in the ending step itself.
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, (10, 3, 6))
    gym_env, sb3 = _vec(), DelayedArmSB3VecEnv(_vec())
    sb3.seed(7)
    obs_g, _ = gym_env.reset(seed=7)
    obs_s = sb3.reset()
    assert np.array_equal(obs_g, obs_s)
    gym_steps = [gym_env.step(a) for a in [*actions[:5], np.zeros((3, 6)), *actions[5:10], np.zeros((3, 6))]]
    for k in range(10):
        sb3.step_async(actions[k])
        obs, rewards, dones, infos = sb3.step_wait()
        g = k if k < 5 else k + 1  # the same step of the Gymnasium env
        assert np.array_equal(rewards, gym_steps[g][1]), k
        if k in (4, 9):  # an episode's last step: done, its last observation kept, the next episode's first returned
            assert dones.all() and all(i["TimeLimit.truncated"] and "cut_short" not in i for i in infos)
            assert np.array_equal(np.stack([i["terminal_observation"] for i in infos]), gym_steps[g][0])
            assert np.array_equal(obs, gym_steps[g + 1][0])
        else:
            assert not dones.any() and np.array_equal(obs, gym_steps[g][0]), k
    assert sb3.get_attr("nv") == [6, 6, 6] and sb3.env_is_wrapped(gymnasium.Wrapper) == [False] * 3
    assert len(sb3.env_method("states")) == 3 and sb3.env_method("states", indices=[1])[0].shape == (3, 12)
    with pytest.raises(nop.ConfigError) as e:
        sb3.set_attr("x", 1, indices=[0])
    assert e.value.field == "indices"
    sb3.close()


def test_an_arm_that_terminates_early_cuts_the_others_short() -> None:
    venv = _vec(action="torque", num_envs=2, config=nop.Config(duration=2.0), action_repeat=20)
    sb3 = DelayedArmSB3VecEnv(venv)
    sb3.seed(1)
    sb3.reset()
    push = np.zeros((2, 6))
    push[0] = venv.single_action_space.high  # arm 0 at its torque limits until |q̇| exceeds max_velocity
    for _ in range(100):
        sb3.step_async(push)
        obs, _, dones, infos = sb3.step_wait()
        if dones.any():
            break
    assert dones.all(), "arm 0 terminated within 2 s"
    assert infos[0]["TimeLimit.truncated"] is False and "cut_short" not in infos[0]
    assert infos[1]["TimeLimit.truncated"] is True and infos[1]["cut_short"] is True
    # Both arms are at their next episode's start, as the vector env's reset() puts them.
    fresh = _vec(action="torque", num_envs=2, config=nop.Config(duration=2.0), action_repeat=20)
    fresh.reset(seed=1)
    assert np.array_equal(obs, fresh.reset()[0])


def test_scale_gives_sb3_a_unit_box() -> None:
    sb3 = DelayedArmSB3VecEnv(_vec(num_envs=2), scale=0.5)
    assert sb3.action_space.low.tolist() == [-1.0] * 6 and sb3.action_space.dtype == np.float32
    sb3.seed(0)
    sb3.reset()
    sb3.step_async(np.full((2, 6), 3.0, dtype=np.float32))  # clipped to 1: a correction of 0.5 N·m
    reference = _vec(num_envs=2)
    reference.reset(seed=0)
    assert np.array_equal(sb3.step_wait()[0], reference.step(np.full((2, 6), 0.5))[0])
    for bad in (0.0, [1.0, 2.0], float("nan")):
        with pytest.raises(nop.ConfigError) as e:
            DelayedArmSB3VecEnv(_vec(num_envs=1), scale=bad)
        assert e.value.field == "scale"


@pytest.mark.parametrize("vec", ["dummy", "nop"])
def test_ppo_trains_a_few_thousand_steps(vec) -> None:
    """PPO collects and learns from 2 048 steps: the episodes SB3 counts have the env's length,
    the policy changes and its losses are finite. (Whether it tracks better after so few steps
    is not asserted: examples/sb3_train.py prints that for a longer run.)"""
    import torch

    torch.set_num_threads(1)
    options = {
        "config": nop.Config(duration=0.5),
        "action": "residual",
        "action_repeat": 10,
        "observe_inputs": False,
        "observe_prediction": True,
    }
    if vec == "nop":
        envs = DelayedArmSB3VecEnv(num_envs=4, threads=2, scale=0.2, **options)
        envs.seed(0)
    else:
        # SB3's advice, as the example does it: the policy's actions in [-1, 1], times 0.2 N·m.
        box = gymnasium.spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        unit = lambda: gymnasium.wrappers.TransformAction(G.DelayedArmEnv(**options), lambda a: 0.2 * np.clip(a, -1.0, 1.0), box)  # noqa: E731
        envs = make_vec_env(unit, n_envs=4, seed=0)
    envs = VecMonitor(envs)
    model = PPO("MlpPolicy", envs, n_steps=128, batch_size=128, n_epochs=4, policy_kwargs={"net_arch": [32, 32]}, seed=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=2048)
    assert model.num_timesteps == 2048
    lengths = [e["l"] for e in model.ep_info_buffer]
    assert len(lengths) >= 4 * 2048 // 4 // 50 - 4 and set(lengths) == {50}, lengths  # 0.5 s of 10 ms steps
    assert all(np.isfinite(e["r"]) and e["r"] < 0 for e in model.ep_info_buffer)
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    assert np.isfinite(model.logger.name_to_value["train/loss"])


def test_the_example_runs(tmp_path) -> None:
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "sb3_train.py"),
            "--timesteps",
            "2048",
            "--eval-episodes",
            "1",
            "--vec",
            "nop",
            "--envs",
            "2",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "zero action (nop alone): RMS tracking" in r.stdout and "trained 2048 steps" in r.stdout and "trained policy" in r.stdout
