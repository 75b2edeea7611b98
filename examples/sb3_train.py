"""Train a policy on nop's delayed arm with Stable-Baselines3 (PPO), a few minutes on a CPU.

    pip install nop[sb3]                            # Stable-Baselines3 (it brings PyTorch)
    python examples/sb3_train.py                    # 100 000 steps, about 3 minutes on 2 cores
    python examples/sb3_train.py --timesteps 2048 --eval-episodes 1   # a smoke run (tests/test_sb3.py runs it)
    python examples/sb3_train.py --vec nop          # the arms in one Rust call (nop.adapters.sb3)

The task: the paper's xArm6 with an input delay D = 0.2 s, measured every 20 to 100 ms with
noise, tracking the paper's sinusoid. The policy acts every 10 ms (``action_repeat=10``) with a
torque *correction* on top of nop's computed torque on the predicted state Ẑ
(``action="residual"``), scaled per joint to ±0.2 of the largest torque nop's controller
commands there (``--scale``); it observes the latest measurement, its age, the desired state
at t + D and Ẑ (``observe_inputs=False`` keeps the observation at 43 values:
Ẑ summarises the inputs in flight). With zero corrections the env is ``nop.simulate``'s loop,
so the baseline printed first is nop's predictor feedback alone. ``--action torque`` learns the
whole torque instead (much harder: expect no useful policy in minutes).

``--vec dummy`` (the default) gives SB3 one Python env per arm (``make_vec_env``: SB3's
``DummyVecEnv``); ``--vec nop`` the arms of ``DelayedArmVecEnv`` stepped together in Rust,
through ``nop.adapters.sb3.DelayedArmSB3VecEnv``. ``make test`` runs a smoke run of both
(tests/test_sb3.py); the figures of a full run are not checked there. See
docs/guide/gymnasium.md.
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np

import nop
import nop.adapters.gym


def torque_scale(fraction: float) -> np.ndarray:
    """`fraction` of the largest torque nop's own controller commands per joint over an
    episode (N·m): the xArm6's joints need from 0.001 N·m (joint6) to 6.7 N·m (joint2)."""
    r = nop.simulate(predictor="numerical", config=nop.Config(duration=2.0), seed=0)
    return fraction * np.maximum(np.abs(r.u_cmd).max(axis=0), 1e-3)


def make_env(action: str, scale: np.ndarray, seed: int) -> gymnasium.Env:
    env = nop.adapters.gym.DelayedArmEnv(
        config=nop.Config(duration=2.0),
        action=action,
        action_repeat=10,
        observe_inputs=False,
        observe_prediction=True,
    )
    # The policy's actions in [-1, 1], as Stable-Baselines3 expects, times `scale` N·m per joint.
    box = gymnasium.spaces.Box(-1.0, 1.0, shape=env.action_space.shape, dtype=np.float64)
    env = gymnasium.wrappers.TransformAction(env, lambda a: scale * np.clip(a, -1.0, 1.0), box)
    env.reset(seed=seed)
    return env


def rms_tracking(env: gymnasium.Env, policy, episodes: int, seed: int) -> tuple[float, int]:
    """RMS of the tracking error at the end of each step over whole episodes, and how many
    episodes terminated (diverged) before their end."""
    errors, ended = [], 0
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            errors.append(info["tracking_error"])
            done = terminated or truncated
            ended += int(terminated)
    return float(np.sqrt(np.mean(np.square(errors)))), ended


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--timesteps", type=int, default=100_000)
    p.add_argument("--action", choices=nop.adapters.gym.ACTIONS, default="residual")
    p.add_argument(
        "--scale",
        type=float,
        default=0.2,
        help="unit action as a fraction of nop's largest torque per joint (default 0.2; try 2 with --action torque)",
    )
    p.add_argument("--envs", type=int, default=4)
    p.add_argument("--vec", choices=("dummy", "nop"), default="dummy", help="SB3's DummyVecEnv of single envs, or nop's vector env")
    p.add_argument("--eval-episodes", type=int, default=3, help="evaluation episodes before and after training (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--verbose", type=int, default=0, help="Stable-Baselines3's verbosity (1: training statistics)")
    a = p.parse_args()
    try:
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize
    except ImportError as e:
        raise SystemExit("this example needs Stable-Baselines3: pip install nop[sb3]") from e
    import torch

    torch.set_num_threads(1)  # small networks: more threads only contend with the environments

    zero = lambda obs: np.zeros(6)  # noqa: E731
    scale = torque_scale(a.scale)
    evaluation = make_env(a.action, scale, 10_000)
    episodes = a.eval_episodes
    rms, ended = rms_tracking(evaluation, zero, episodes, 10_000)
    what = "nop alone" if a.action == "residual" else "no torque"
    print(f"zero action ({what}): RMS tracking {rms:.4f}, {ended} of {episodes} evaluation episodes terminated")

    if a.vec == "nop":
        from nop.adapters.sb3 import DelayedArmSB3VecEnv

        vec = DelayedArmSB3VecEnv(
            num_envs=a.envs,
            threads=min(2, a.envs),
            config=nop.Config(duration=2.0),
            action=a.action,
            action_repeat=10,
            observe_inputs=False,
            observe_prediction=True,
            scale=scale,
        )
        vec.seed(a.seed)
    else:
        vec = make_vec_env(lambda: make_env(a.action, scale, a.seed), n_envs=a.envs, seed=a.seed)
    # Observations and returns normalised by running statistics (the returns are large sums).
    envs = VecNormalize(vec, gamma=0.98)
    # Small corrections to begin with (exp(-2) ≈ 0.14 of `scale`): random ±scale torques would
    # shake the light wrist joints off the reference before anything is learned.
    kwargs = {"log_std_init": -2.0, "net_arch": [64, 64]}
    model = PPO(
        "MlpPolicy", envs, n_steps=256, batch_size=256, learning_rate=3e-4, gamma=0.98, policy_kwargs=kwargs, seed=a.seed, verbose=a.verbose
    )
    start = time.perf_counter()
    model.learn(total_timesteps=a.timesteps)
    print(f"trained {a.timesteps} steps ({a.timesteps * 10} ticks) in {time.perf_counter() - start:.0f} s")

    envs.training = False
    policy = lambda obs: model.predict(envs.normalize_obs(obs), deterministic=True)[0]  # noqa: E731
    rms, ended = rms_tracking(evaluation, policy, episodes, 10_000)
    print(f"trained policy: RMS tracking {rms:.4f}, {ended} of {episodes} terminated (the same evaluation episodes)")


if __name__ == "__main__":
    main()
