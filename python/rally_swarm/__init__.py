"""rally's DS-CEFC task (a UAV swarm covering decaying target regions while a pursuer hunts it)
for Python learners: a PettingZoo ParallelEnv and a vectorised VecEnv, both stepped by rally's
Rust core (``rally_swarm._core``); there is no second simulator here.

    import rally_swarm
    env = rally_swarm.parallel_env(scenario="cihrl", set=["uav.count=8"], level="high")
    obs, infos = env.reset(seed=7)
    while env.agents:
        obs, rewards, terms, truncs, infos = env.step({a: env.action_space(a).sample() for a in env.agents})

Levels:
  * ``"high"``: an action is a goal index of the grid G, once per decision window
    (``episode.decision_interval`` steps); the formation controller, the QP safety filter and the
    dynamics run inside (the paper's pi_H setting). Every goal is legal, so there is no mask.
  * ``"low"``: an action is a 2-D acceleration in m/s^2 (world frame) every step, MPE-like, in
    ``Box(-max_accel, max_accel, (2,))``.

Observations (float32, ``obs_dim`` wide, the layout of rally's goal networks): own position / half
width (2), own velocity (2), pursuer seen flag, relative position / half width, velocity (5), per
active target slot relative position / half width and urgency (3 each), range rays / ray range,
neighbour count / 8 (1), one-hot own goal (|G|), share of the agents in reach flying to each goal
(|G|). ``state()`` is the global state of the CTDE critics.

Rewards: the team reward R, the same for every agent; a step's reward is what it adds to the
episode return of ``rally eval`` (by default the window's mean step reward), so the rewards of an
episode add up to that return. ``infos[agent]["reward_parts"]`` has its weighted, signed
components (they add up to the reward). An episode ends at its step limit: a truncation.
"""

from __future__ import annotations

import functools
import json
from typing import Any, Dict, Iterable, Optional, Union

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv

from ._core import Env, VecEnv, scenario_names

__all__ = ["RallyParallelEnv", "parallel_env", "Env", "VecEnv", "scenario_names"]

ConfigArg = Union[None, str, Iterable[str]]


def _files(config: ConfigArg) -> Optional[list]:
    if config is None:
        return None
    if isinstance(config, (str, bytes)) or hasattr(config, "__fspath__"):
        return [str(config)]
    return [str(c) for c in config]


class RallyParallelEnv(ParallelEnv):
    """The DS-CEFC task as a PettingZoo ParallelEnv (agents ``uav_0`` .. ``uav_{n-1}``)."""

    metadata = {"name": "rally_dscefc_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(
        self,
        config: ConfigArg = None,
        scenario: Optional[str] = None,
        set: Iterable[str] = (),
        level: str = "high",
        render_mode: Optional[str] = None,
        render_size: tuple = (600, 600),
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not one of None, 'rgb_array'")
        self.render_mode = render_mode
        self.render_size = tuple(render_size)
        self._core = Env(config=_files(config), scenario=scenario, set=list(set), level=level)
        self.level = level
        n = self._core.num_agents
        self.possible_agents = [f"uav_{i}" for i in range(n)]
        self.agents: list = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        d, m = self._core.obs_dim, float(self._core.max_accel)

        def act():
            if level == "high":
                return spaces.Discrete(self._core.num_goals)
            return spaces.Box(-m, m, (2,), np.float32)

        # One space object per agent, so that seeding one agent's space leaves the others alone.
        self.observation_spaces = {a: spaces.Box(-np.inf, np.inf, (d,), np.float32) for a in self.possible_agents}
        self.action_spaces = {a: act() for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (self._core.state_dim,), np.float32)
        self._next_seed = self._core.seed

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return self.observation_spaces[agent]

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return self.action_spaces[agent]

    @property
    def max_num_agents(self) -> int:
        return len(self.possible_agents)

    @property
    def max_steps(self) -> int:
        """Learner steps in a full episode (decision windows, or simulation steps at level low)."""
        return self._core.max_steps

    def _observations(self) -> Dict[str, np.ndarray]:
        obs = self._core.observe()
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts episode ``seed``; without one, the config's ``seed``, then the next seeds."""
        if seed is None:
            seed = self._next_seed
        seed = int(seed)
        if seed < 0:
            raise ValueError(f"seed {seed} is negative")
        self._next_seed = seed + 1
        self._core.reset(seed)
        self.agents = list(self.possible_agents)
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: Dict[str, Any]):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for agent {missing[0]}")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"unknown agent {unknown[0]!r}")
        try:
            if self.level == "high":
                goals = np.empty(len(self.possible_agents), np.int64)
                for a in self.possible_agents:
                    v = np.asarray(actions[a])
                    if v.size != 1 or not np.issubdtype(v.dtype, np.integer):
                        raise ValueError(f"agent {self._index[a]}: a goal is one integer, got {actions[a]!r}")
                    goals[self._index[a]] = int(v.reshape(()))
                reward, parts, done = self._core.step_goals(goals)
            else:
                accel = np.empty((len(self.possible_agents), 2), np.float64)
                for a in self.possible_agents:
                    v = np.asarray(actions[a], dtype=np.float64)
                    if v.shape != (2,):
                        raise ValueError(f"agent {self._index[a]}: an acceleration has shape (2,), got {v.shape}")
                    accel[self._index[a]] = v
                reward, parts, done = self._core.step_accel(accel)
        except ValueError as e:
            # The core names the agent by index; say its PettingZoo name too.
            msg = str(e)
            if msg.startswith("agent "):
                i = int(msg.split()[1].rstrip(":"))
                msg = f"{self.possible_agents[i]} ({msg})"
            raise ValueError(msg) from None
        obs = self._observations()
        rewards = {a: float(reward) for a in self.agents}
        terminations = {a: False for a in self.agents}
        truncations = {a: bool(done) for a in self.agents}
        infos = {a: {"reward_parts": dict(parts)} for a in self.agents}
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return self._core.state()

    def baseline_actions(self) -> Dict[str, int]:
        """What the configured rally policy (``policy.kind``, rules by default) would pick now."""
        goals = self._core.baseline_goals()
        return {a: int(goals[i]) for i, a in enumerate(self.possible_agents)}

    @property
    def episode_return(self) -> float:
        """The return so far, added up as ``rally eval`` adds it."""
        return self._core.episode_return

    def episode_info(self) -> dict:
        """The episode statistics of ``rally eval``'s results (targets completed, collisions, ...)."""
        return json.loads(self._core.info_json())

    def render(self):
        """With ``render_mode="rgb_array"``: the arena now, drawn by ``rally replay``'s renderer, as
        a uint8 array of shape (height, width, 3); else None."""
        if self.render_mode != "rgb_array":
            return None
        w, h = self.render_size
        return self._core.render(int(w), int(h))

    def close(self):
        pass


def parallel_env(**kwargs) -> RallyParallelEnv:
    """``RallyParallelEnv(config=None, scenario=None, set=(), level="high")``."""
    return RallyParallelEnv(**kwargs)
