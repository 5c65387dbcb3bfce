"""The buoy-winch environment of the buoy project, for Python.

The simulator is the project's Rust one (``buoy._native``): the same seed and actions give the
observations and rewards ``buoy sim rollout --preset paper`` gives, to the last bit.

    import gymnasium as gym
    import buoy  # registers buoy/Buoy-v0

    env = gym.make("buoy/Buoy-v0", env="env2", mu=5.0)
    envs = gym.make_vec("buoy/Buoy-v0", num_envs=1024, vectorization_mode="vector_entry_point")

``Controller("mpc")`` and ``Controller("greedy")`` are the scripted yardsticks; they act on
``info["raw_obs"]``. ``action_space="continuous"`` gives a ``Box`` of 2-D acceleration commands
on the unit disc instead of the paper's five actions (``Controller("cem")`` is its planner).
"""

from importlib.metadata import PackageNotFoundError, version

from ._native import ACTION_DIM, NUM_ACTIONS, RAW_OBS_DIM, STEP_FIELDS, Controller, env_seed
from .envs import BuoyEnv, BuoyVectorEnv, env_config

try:
    __version__ = version("buoy")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0+unknown"

__all__ = [
    "ACTION_DIM",
    "BuoyEnv",
    "BuoyVectorEnv",
    "Controller",
    "NUM_ACTIONS",
    "RAW_OBS_DIM",
    "STEP_FIELDS",
    "env_config",
    "env_seed",
]


def _register():
    import gymnasium

    if "buoy/Buoy-v0" not in gymnasium.registry:
        gymnasium.register(
            id="buoy/Buoy-v0",
            entry_point="buoy.envs:BuoyEnv",
            vector_entry_point="buoy.envs:BuoyVectorEnv",
            # The episode ends by the simulator's own truncation at T = config.horizon.
            max_episode_steps=None,
            disable_env_checker=False,
        )


_register()
