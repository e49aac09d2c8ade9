"""Ray RLlib (the distributed engine) trains shared-parameter PPO on the high level for a few
iterations with one env runner: the episodes it samples are the environment's (whole episodes of
its decision windows, one team reward for every agent), and the loss stays finite."""

import math
import os

import pytest

ray = pytest.importorskip("ray") if not os.environ.get("RALLY_REQUIRE_RLLIB") else __import__("ray")

from rally_swarm.rllib import make_env, ppo_config  # noqa: E402

SMALL = {"set": ["uav.count=4", "episode.steps=200"], "level": "high"}


@pytest.fixture(scope="module")
def ray_session():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    yield
    ray.shutdown()


def test_the_rllib_env_is_the_parallel_env():
    env = make_env(dict(SMALL))
    obs, infos = env.reset(seed=3)
    assert sorted(obs) == [f"uav_{i}" for i in range(4)]
    env2 = make_env(dict(SMALL, global_state=True))
    obs2, _ = env2.reset(seed=3)
    assert obs2["uav_0"].shape[0] > obs["uav_0"].shape[0]
    assert (obs2["uav_0"][: obs["uav_0"].shape[0]] == obs["uav_0"]).all()


def test_ppo_trains_a_shared_policy_for_a_few_iterations(ray_session):
    config = ppo_config(
        env_config=dict(SMALL),
        num_env_runners=1,
        train_batch_size_per_learner=32,
        minibatch_size=16,
        num_epochs=1,
        lr=1e-3,
    )
    algo = config.build_algo()
    try:
        results = [algo.train() for _ in range(3)]
    finally:
        algo.stop()
    last = results[-1]
    er = last["env_runners"]
    sampled = er["num_env_steps_sampled_lifetime"]
    assert sampled >= 3 * 32
    # An env step is a decision window: 200 steps are 4 windows, so whole episodes of 4 each.
    assert er["num_episodes_lifetime"] == sampled // 4, er
    # The team reward: every agent's return is the same, and the episode return is their sum.
    per_agent = list(er["agent_episode_returns_mean"].values())
    assert len(per_agent) == 4 and max(per_agent) == min(per_agent), per_agent
    assert er["episode_return_mean"] == pytest.approx(4 * per_agent[0], rel=1e-9)
    assert math.isfinite(per_agent[0]) and per_agent[0] < 0
    stats = last["learners"]["shared"]
    assert math.isfinite(stats["total_loss"]), stats
