"""Shared-parameter PPO on rally's DS-CEFC task with Ray RLlib, on one machine or a Ray cluster.

One policy for every UAV at the high level (a goal of G per decision window); with
``--global-state`` the shared value function also sees the global state s (MAPPO's centralised
input; the policy sees it too, see rally_swarm.rllib). Env runners step rally in parallel:
each runs its own copies of the Rust environment.

    pip install ./python "ray[rllib]==2.52.1" torch
    python examples/rllib_mappo.py --runners 2 --iterations 50 --scenario cihrl
    # on a Ray cluster (ray start --head on one node, ray start --address=HEAD:6379 on the others):
    python examples/rllib_mappo.py --address auto --runners 64 --iterations 500

Every node needs the rally_swarm wheel installed (the same `pip install ./python`, or
``runtime_env={"pip": [...]}``); the script is the same on one machine and on a cluster.
"""

import argparse
import json

import ray

from rally_swarm.rllib import ppo_config


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--address", default=None, help="Ray cluster address ('auto' inside a cluster); default: local")
    p.add_argument("--runners", type=int, default=2, help="env runners (sampling workers)")
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--scenario", default=None, help="a built-in rally scenario (cihrl, dense, ...)")
    p.add_argument("--config", action="append", default=None, help="a rally TOML config layer (repeatable)")
    p.add_argument("--set", action="append", default=[], help="a rally key=value override (repeatable)")
    p.add_argument("--global-state", action="store_true", help="append the global state to every observation")
    p.add_argument("--batch", type=int, default=4000, help="env steps (decision windows) per training batch")
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint", default=None, help="directory to save the trained algorithm in")
    a = p.parse_args()

    ray.init(address=a.address)
    env_config = {"scenario": a.scenario, "config": a.config, "set": a.set, "level": "high",
                  "global_state": a.global_state}
    algo = ppo_config(env_config, num_env_runners=a.runners, seed=a.seed, lr=a.lr,
                      train_batch_size_per_learner=a.batch, minibatch_size=min(512, a.batch)).build_algo()
    for i in range(a.iterations):
        r = algo.train()
        er = r["env_runners"]
        print(json.dumps({"iteration": i + 1, "env_steps": er["num_env_steps_sampled_lifetime"],
                          "episode_return_mean": er.get("episode_return_mean")}), flush=True)
    if a.checkpoint:
        print("saved:", algo.save(a.checkpoint))
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
