"""Ray RLlib glue: the DS-CEFC ParallelEnv registered as an RLlib multi-agent env, and a PPO config
with one policy shared by every UAV (parameter sharing, as MAPPO and CIHRL's learners use).

    from rally_swarm.rllib import ppo_config
    algo = ppo_config(env_config={"scenario": "cihrl"}, num_env_runners=4).build_algo()
    for _ in range(100):
        print(algo.train()["env_runners"]["episode_return_mean"])

``env_config`` takes the keyword arguments of ``rally_swarm.parallel_env`` (config, scenario,
set, level) plus ``global_state``: True appends the global state s to every agent's observation,
so the shared value function sees what a centralised MAPPO critic sees (the policy then sees it
too; a critic-only state needs a custom RLModule).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

import rally_swarm

ENV_NAME = "rally_dscefc"


class _WithState(rally_swarm.RallyParallelEnv):
    """Each observation followed by the global state."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self._core.obs_dim + self._core.state_dim
        self.observation_spaces = {a: spaces.Box(-np.inf, np.inf, (d,), np.float32) for a in self.possible_agents}

    def _observations(self):
        obs, s = self._core.observe(), self._core.state()
        return {a: np.concatenate([obs[i], s]) for i, a in enumerate(self.possible_agents)}


def make_env(env_config: dict | None = None):
    """The RLlib env of ``env_config`` (see the module doc)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    cfg = dict(env_config or {})
    with_state = bool(cfg.pop("global_state", False))
    cls = _WithState if with_state else rally_swarm.RallyParallelEnv
    return ParallelPettingZooEnv(cls(**cfg))


def register() -> str:
    """Registers the env with Ray Tune under ``ENV_NAME`` and returns the name."""
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_env)
    return ENV_NAME


def ppo_config(env_config: dict | None = None, num_env_runners: int = 1, seed: int = 0, **training):
    """A PPOConfig on the registered env with one policy, ``shared``, for every agent;
    ``training`` goes to ``.training(...)`` (e.g. lr, train_batch_size_per_learner)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    name = register()
    return (
        PPOConfig()
        .environment(name, env_config=dict(env_config or {}))
        .framework("torch")
        .env_runners(num_env_runners=num_env_runners)
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *args, **kwargs: "shared")
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec()}))
        .training(**training)
        .debugging(seed=seed)
    )
