"""Gymnasium's interfaces over the Rust simulator: ``BuoyEnv`` (one environment) and
``BuoyVectorEnv`` (N environments stepped in one call, same-step autoreset)."""

from __future__ import annotations

import copy
import json
import os
import tomllib
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from . import _native

MODES = ("env1", "env2", "path1", "path2")


def env_config(config: str | os.PathLike | dict | None = None, **overrides: Any) -> str | None:
    """The ``[env]`` table the simulator reads, as JSON: ``config`` is a path to a ``buoy``
    config file or TOML text (its ``[env]`` table, or the whole document when it has none), or
    a dict of ``[env]`` keys; ``overrides`` (``mu=5.0``, ``policy_input={"relative": True}``)
    are merged over it key by key. Unknown keys are refused by the simulator. ``None`` and no
    overrides: the specification's defaults, as ``buoy sim rollout --preset paper`` without ``--config``."""
    if config is None and not overrides:
        return None
    if config is None:
        table: dict = {}
    elif isinstance(config, dict):
        table = copy.deepcopy(config)
    else:
        text = os.fspath(config)
        if os.path.exists(text):
            with open(text, "rb") as f:
                doc = tomllib.load(f)
        else:
            doc = tomllib.loads(text)
        table = doc.get("env", doc)
    _merge(table, overrides)
    return json.dumps(table, allow_nan=False)


def _merge(base: dict, top: dict) -> None:
    for k, v in top.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        else:
            base[k] = copy.deepcopy(v)


def _info(raw_obs: np.ndarray, fields: np.ndarray) -> dict[str, Any]:
    info = {name: fields[..., j] for j, name in enumerate(_native.STEP_FIELDS)}
    info["raw_obs"] = raw_obs
    return info


def _action_space(sim) -> spaces.Space:
    """``Discrete(n)`` over the config's action set (5 for the paper's, 9, 17 or 33 for the
    finer sets of the disc), or for ``action_space = "continuous"`` a ``float32`` ``Box`` of the
    2-D command in [−1, 1]², Gymnasium's convention (the simulator widens it exactly to f64 and
    takes any command onto the unit disc)."""
    if sim.action_space == "continuous":
        return spaces.Box(-1.0, 1.0, shape=(_native.ACTION_DIM,), dtype=np.float32)
    return spaces.Discrete(sim.num_actions)


class BuoyEnv(gymnasium.Env):
    """One buoy–winch environment: ``Discrete(5)`` buoy actions (stay, +y, −y, +x, −x), a finer
    discrete set of the disc (``action_space="discrete17"``: stay + 8 headings × 2 magnitudes;
    ``discrete9``, ``discrete33``) or, with ``action_space="continuous"``, a ``Box`` of 2-D acceleration commands taken onto the unit
    disc; the policy input as a ``float32`` ``Box`` (11 values, more with
    ``[env.policy_input]``), the reward of Eq. (5). Episodes never terminate; they truncate at
    the horizon.

    ``env`` is the mode (env1, env2, path1, path2); ``config`` a ``buoy`` config file, TOML text
    or a dict of ``[env]`` keys; other keyword arguments set ``[env]`` keys (``mu=5.0``).
    ``reset(seed=s)`` starts exactly the episode ``buoy sim rollout --preset paper --seed s`` runs; a reset
    without a seed continues the environment's random stream. ``info`` carries ``raw_obs``
    (Eq. (1), float64), the reward's parts, the tracking error, cable lengths, depth, streak
    and ``t``."""

    metadata = {"render_modes": []}

    def __init__(self, env: str = "env2", config=None, seed: int = 0, **overrides: Any):
        if env not in MODES:
            raise ValueError(f"unknown environment {env!r} (expected one of {', '.join(MODES)})")
        self.mode = env
        self._toml = env_config(config, **overrides)
        self._sim = _native.Env(env, seed, self._toml)
        dim = self._sim.obs_dim
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self.action_space = _action_space(self._sim)
        self.continuous = self._sim.action_space == "continuous"
        self.horizon = self._sim.horizon

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"BuoyEnv.reset takes no options, got {sorted(options)}")
        obs = self._sim.reset(seed)
        return obs, {"raw_obs": self._sim.raw_observation()}

    def step(self, action):
        if self.continuous:
            # float32 or float64; either widens exactly to the simulator's f64.
            a = np.asarray(action).reshape(-1)
            action = [float(v) for v in a]
        else:
            action = int(action)
        obs, reward, terminated, truncated, info = self._sim.step(action)
        return obs, reward, terminated, truncated, info

    @property
    def config_toml(self) -> str:
        """The environment's whole config, as TOML."""
        return self._sim.config


class BuoyVectorEnv(VectorEnv):
    """``num_envs`` environments in one Rust ``VecEnv``: one ``step`` call steps them all with
    no Python loop and the GIL released (``threads`` worker threads). Environment i is exactly
    ``BuoyEnv(env, seed=env_seed(seed, i))``. Autoreset is Gymnasium's same-step mode: a
    truncated environment's returned observation is its new s_0, and ``info["final_obs"]``
    (masked by ``info["_final_obs"]``) holds the final one, the one to bootstrap from."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        env: str = "env2",
        config=None,
        seed: int = 0,
        threads: int = 1,
        **overrides: Any,
    ):
        if env not in MODES:
            raise ValueError(f"unknown environment {env!r} (expected one of {', '.join(MODES)})")
        self.num_envs = int(num_envs)
        self.mode = env
        self._toml = env_config(config, **overrides)
        self._sim = _native.VecEnv(env, self.num_envs, seed, threads, self._toml)
        dim = self._sim.obs_dim
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self.single_action_space = _action_space(self._sim)
        self.continuous = self._sim.action_space == "continuous"
        self.observation_space = gymnasium.vector.utils.batch_space(
            self.single_observation_space, self.num_envs
        )
        self.action_space = gymnasium.vector.utils.batch_space(
            self.single_action_space, self.num_envs
        )
        self.horizon = self._sim.horizon

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:
            raise ValueError(f"BuoyVectorEnv.reset takes no options, got {sorted(options)}")
        if isinstance(seed, (list, tuple)):
            raise ValueError("BuoyVectorEnv.reset takes one seed (environment i uses env_seed(seed, i))")
        if seed is not None:
            self._np_random, self._np_random_seed = gymnasium.utils.seeding.np_random(seed)
        return self._sim.reset(seed), {}

    def step(self, actions):
        if self.continuous:
            # Shape and values are checked by the native VecEnv ([n, 2], finite); float32 (the
            # Box's dtype) passes as it is.
            a = np.asarray(actions)
            actions = np.ascontiguousarray(a, dtype=a.dtype if a.dtype == np.float32 else np.float64)
        else:
            actions = np.ascontiguousarray(actions, dtype=np.int64).reshape(-1)
        obs, rewards, terminated, truncated, final_obs, raw_obs, fields = self._sim.step(actions)
        info = _info(raw_obs, fields)
        ended = terminated | truncated
        if ended.any():
            final = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(ended):
                final[i] = final_obs[i]
            info["final_obs"], info["_final_obs"] = final, ended
            info["final_info"] = {k: v.copy() for k, v in _info(raw_obs, fields).items()}
            info["final_info"].update({f"_{k}": ended for k in list(info["final_info"])})
            info["_final_info"] = ended
        return obs, rewards, terminated, truncated, info
