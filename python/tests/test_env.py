"""The Python face against PettingZoo's own API and seed tests, and against rally itself: the CLI's
results.json for the same seed, the Rust VecEnv against single environments, bad input raising
ValueError with the key or agent named, reward components adding up to the reward."""

import json
import os
import subprocess

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import rally_swarm

# Small scenes keep the suite fast: 6 UAVs, 160 steps (windows of 50: 50 + 50 + 50 + 10).
SMALL = ["uav.count=6", "episode.steps=160", "seed=40"]


def small(level="high", extra=()):
    return rally_swarm.parallel_env(set=SMALL + list(extra), level=level)


@pytest.mark.parametrize("level", ["high", "low"])
def test_pettingzoo_parallel_api(level):
    parallel_api_test(small(level), num_cycles=200)


@pytest.mark.parametrize("level", ["high", "low"])
def test_pettingzoo_parallel_seed(level):
    parallel_seed_test(lambda: small(level))


def test_spaces_and_shapes_follow_the_config():
    env = small()
    obs, infos = env.reset(seed=3)
    assert env.agents == [f"uav_{i}" for i in range(6)]
    core = env._core
    # own 4 + pursuer 5 + 3 per target slot + rays + neighbour count + 2 |G| (grid 4 x 4 by default).
    g = core.num_goals
    assert env.action_space("uav_0").n == g
    assert obs["uav_0"].dtype == np.float32 and obs["uav_0"].shape == (core.obs_dim,)
    for o in obs.values():
        assert o[-2 * g : -g].sum() == 1.0  # one-hot own goal
    assert env.state().shape == (core.state_dim,)
    assert env.max_steps == 4
    low = small("low")
    assert low.action_space("uav_0").shape == (2,)
    assert low.action_space("uav_0").high[0] == pytest.approx(core.max_accel)
    assert low.max_steps == 160


def test_a_bad_key_or_value_is_a_value_error_naming_it():
    with pytest.raises(ValueError, match="uav.cuont"):
        rally_swarm.parallel_env(set=["uav.cuont=3"])
    with pytest.raises(ValueError, match="uav.count"):
        rally_swarm.parallel_env(set=["uav.count=0"])
    with pytest.raises(ValueError, match="no-such-scenario"):
        rally_swarm.parallel_env(scenario="no-such-scenario")
    with pytest.raises(ValueError, match="level"):
        rally_swarm.parallel_env(level="middle")
    with pytest.raises(ValueError, match="missing.toml"):
        rally_swarm.parallel_env(config="missing.toml")


def test_an_action_out_of_range_names_the_agent():
    env = small()
    env.reset(seed=1)
    actions = {a: 0 for a in env.agents}
    actions["uav_2"] = env.action_space("uav_2").n
    with pytest.raises(ValueError, match="uav_2"):
        env.step(actions)
    del actions["uav_2"]
    with pytest.raises(ValueError, match="uav_2"):
        env.step(actions)
    low = small("low")
    low.reset(seed=1)
    acts = {a: np.zeros(2) for a in low.agents}
    acts["uav_4"] = np.array([np.nan, 0.0])
    with pytest.raises(ValueError, match="uav_4"):
        low.step(acts)


@pytest.mark.parametrize("level", ["high", "low"])
def test_reward_parts_add_up_to_the_reward_and_rewards_to_the_return(level):
    env = small(level)
    env.reset(seed=5)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(i)
    total = 0.0
    while env.agents:
        acts = {a: env.action_space(a).sample() for a in env.agents}
        _, rew, _, trunc, infos = env.step(acts)
        r = rew["uav_0"]
        assert all(v == r for v in rew.values())
        parts = infos["uav_0"]["reward_parts"]
        s = sum(parts[k] for k in ("completion", "formation", "navigation", "enemy", "collision"))
        assert s == pytest.approx(r, rel=1e-9, abs=1e-9)
        # C and N are >= 0 and enter R with + and -; F may go below 0 (its lag term).
        assert parts["completion"] >= 0 and parts["navigation"] <= 0
        total += r
    assert all(trunc.values())
    assert total == pytest.approx(env.episode_return, rel=1e-12)


def test_the_python_episode_is_the_cli_episode(tmp_path):
    """The baseline policy's goals stepped from Python give results.json's return, bit for bit."""
    binary = os.environ.get("RALLY_BIN", "target/release/rally")
    if not os.path.exists(binary):
        pytest.fail(f"RALLY_BIN={binary} does not exist: build rally first (tests/python.sh does)")
    out = tmp_path / "run"
    sets = []
    for s in SMALL:
        sets += ["--set", s]
    subprocess.run([binary, "eval", "--episodes", "2", *sets, "--out", str(out), "--quiet"], check=True,
                   stdout=subprocess.DEVNULL)
    results = json.loads((out / "results.json").read_text())
    env = small()
    for ep in results["episodes"]:
        env.reset(seed=ep["seed"])
        total = 0.0
        while env.agents:
            _, rew, _, _, _ = env.step(env.baseline_actions())
            total += rew["uav_0"]
        assert env.episode_return == ep["reward"], ep["seed"]
        assert total == ep["reward"], ep["seed"]
        info = env.episode_info()
        assert info["targets_completed"] == ep["info"]["targets_completed"]
        assert info["collisions"] == ep["info"]["collisions"]
        assert info == ep["info"]


def test_vecenv_steps_like_separate_envs_and_resets_to_fresh_seeds():
    n = 3
    vec = rally_swarm.VecEnv(n, set=SMALL, threads=2)
    obs = vec.reset(100)
    assert obs.shape == (n, 6, vec.obs_dim) and len(vec) == n
    singles = [rally_swarm.Env(set=SMALL) for _ in range(n)]
    for i, e in enumerate(singles):
        e.reset(100 + i)
        assert np.array_equal(e.observe(), obs[i])
    rng = np.random.default_rng(7)
    for window in range(vec.max_steps):
        goals = rng.integers(0, vec.num_goals, size=(n, 6), dtype=np.int64)
        obs, rewards, dones = vec.step(goals)
        for i, e in enumerate(singles):
            r, _, d = e.step_goals(goals[i])
            assert rewards[i] == r and dones[i] == d
            if not d:
                assert np.array_equal(e.observe(), obs[i])
    assert dones.all()
    returns = vec.final_returns()
    assert list(returns) == [e.episode_return for e in singles]
    # Each environment went on to its next seed: 100 + i + n.
    for i in range(n):
        e = rally_swarm.Env(set=SMALL)
        e.reset(100 + i + n)
        assert np.array_equal(e.observe(), obs[i])
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((n, 5), np.int64))
    bad = np.zeros((n, 6), np.int64)
    bad[1, 3] = -1
    with pytest.raises(ValueError, match="environment 1: agent 3"):
        vec.step(bad)


def test_low_level_vecenv_takes_accelerations():
    vec = rally_swarm.VecEnv(2, set=SMALL + ["safety.enabled=false"], level="low", threads=1)
    obs = vec.reset(0)
    a = np.zeros((2, 6, 2))
    a[:, :, 0] = 3.0
    obs2, rewards, dones = vec.step(a)
    # Own velocity x (feature 2) grew for every UAV of both environments.
    assert (obs2[:, :, 2] > obs[:, :, 2]).all()
    assert not dones.any()


def test_render_draws_the_arena_as_rgb():
    env = rally_swarm.parallel_env(set=SMALL, render_mode="rgb_array", render_size=(320, 240))
    env.reset(seed=2)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    # A white background with drawn bodies: mostly white, but not only.
    white = (frame == 255).all(axis=2).mean()
    assert 0.5 < white < 0.999, white
    env.step(env.baseline_actions())
    assert not np.array_equal(env.render(), frame)  # the swarm moved, the title's step changed
    assert small().render() is None
    with pytest.raises(ValueError, match="cannot render"):
        env._core.render(10, 10)
