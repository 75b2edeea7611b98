"""Stable-Baselines3's ``VecEnv`` over nop's vector env (``pip install nop[sb3]``).

``nop/DelayedArm-v0`` passes SB3's ``check_env`` as it is and trains with
``make_vec_env`` (one Python env per arm, SB3's ``DummyVecEnv``). ``DelayedArmSB3VecEnv``
gives SB3 the N arms of ``DelayedArmVecEnv`` stepped in one Rust call instead::

    from stable_baselines3 import PPO
    from nop.adapters.sb3 import DelayedArmSB3VecEnv

    envs = DelayedArmSB3VecEnv(num_envs=16, threads=2, action="residual", action_repeat=10, scale=0.5)
    PPO("MlpPolicy", envs).learn(100_000)

What it changes to meet SB3's API (``reset()`` returns the observations only; ``step_async``
/ ``step_wait``; ``dones`` and a list of infos; an ended episode reset within the same step,
its last observation in ``infos[i]["terminal_observation"]`` and a truncation marked
``infos[i]["TimeLimit.truncated"]``):

- **Resets.** Gymnasium's vector env resets an ended arm at the *next* step (ignoring that
  step's action); SB3 expects it reset at once. The arms are reset together
  (``DelayedArmVecEnv.reset()``: the next episode of every arm, the episodes SB3 sees those of
  the Gymnasium vector env, bit for bit). Every arm's episode truncates at ``config.duration``
  on the same step, so normally all end together. When some arms *terminate* early (the
  plant's or Ẑ's |q̇| beyond ``config.max_velocity``), the other arms' episodes are cut there
  too: reported done, as truncated (``TimeLimit.truncated``, SB3 bootstraps them from their
  ``terminal_observation``), with ``infos[i]["cut_short"] = True``. The core has no reset of
  one arm alone.
- **Actions.** With ``scale`` (N·m: one, or one per joint) the action space is
  Box(−1, 1) (SB3's advice) and the torque or correction is ``scale · clip(a, −1, 1)``;
  without it, ``DelayedArmVecEnv``'s N·m box.
- **Seeds.** ``seed(s)`` seeds the next ``reset()``: arm i then draws (s, i) as in
  ``DelayedArmVecEnv.reset(seed=s)`` (SB3's per-env seeds s + i are not used: nop's arms take
  their index themselves).
- ``get_attr`` / ``set_attr`` / ``env_method`` reach the one ``DelayedArmVecEnv`` behind
  every arm (the same value for every index); ``env_is_wrapped`` is False (no per-arm
  wrappers). Other arguments: as ``DelayedArmVecEnv``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from nop.adapters.gym import DelayedArmVecEnv
from nop.errors import config_error


class DelayedArmSB3VecEnv(VecEnv):
    """SB3's ``VecEnv`` over a ``DelayedArmVecEnv`` (module doc): `venv`, or one made from
    `kwargs`; `scale`: the unit action in N·m (one, or one per joint), None for N·m actions."""

    def __init__(self, venv: DelayedArmVecEnv | None = None, scale: Any = None, **kwargs: Any) -> None:
        if venv is not None and kwargs:
            raise config_error("venv", repr(venv), f"either venv= or DelayedArmVecEnv's arguments ({', '.join(kwargs)}), not both")
        self.venv = venv if venv is not None else DelayedArmVecEnv(**kwargs)
        nv = self.venv.nv
        single = self.venv.single_action_space
        assert isinstance(single, spaces.Box)
        if scale is None:
            self.scale: np.ndarray | None = None
            action_space: spaces.Box = single
        else:
            s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (nv,)) if np.ndim(scale) == 0 else np.asarray(scale, dtype=np.float64)
            if s.shape != (nv,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
                raise config_error("scale", np.asarray(scale).tolist(), f"N·m > 0 per unit action: one, or {nv} (one per joint)")
            self.scale = s.copy()
            action_space = spaces.Box(-1.0, 1.0, shape=(nv,), dtype=np.float32)
        super().__init__(self.venv.num_envs, self.venv.single_observation_space, action_space)
        self._actions: np.ndarray | None = None
        self._started = False

    def reset(self) -> VecEnvObs:
        """Every arm to its next episode (the first: of the seed ``seed()`` set, else a random one)."""
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        obs, _ = self.venv.reset(seed=seed)
        self._reset_seeds()
        self.reset_infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        self._started = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, self.venv.nv)
        self._actions = a if self.scale is None else self.scale * np.clip(a, -1.0, 1.0)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None or not self._started:
            raise gymnasium.error.ResetNeeded("call reset() and step_async() before step_wait()")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        ended = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if "divergence" in info:
            for d in np.flatnonzero(info["_divergence"]).tolist():
                infos[d]["divergence"] = info["divergence"][d]
        if not ended.any():
            return obs, rewards, ended, infos
        for i in range(self.num_envs):
            infos[i]["terminal_observation"] = obs[i].copy()
            infos[i]["TimeLimit.truncated"] = not bool(terminated[i])
            if not ended[i]:
                infos[i]["cut_short"] = True
        # The arms reset together: the next episode of every arm (module doc).
        obs, _ = self.venv.reset()
        return obs, rewards, np.ones(self.num_envs, dtype=bool), infos

    def close(self) -> None:
        self.venv.close()

    def _count(self, indices: VecEnvIndices) -> int:
        return len(list(self._get_indices(indices)))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * self._count(indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        chosen = list(self._get_indices(indices))
        if sorted(chosen) != list(range(self.num_envs)):
            raise config_error("indices", chosen, f"every arm (0 … {self.num_envs - 1}): the arms share one DelayedArmVecEnv")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * self._count(indices)

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False] * self._count(indices)

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs

    def __repr__(self) -> str:
        return f"DelayedArmSB3VecEnv({self.venv!r}, scale={None if self.scale is None else self.scale.tolist()})"


__all__ = ["DelayedArmSB3VecEnv"]
