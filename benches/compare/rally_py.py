"""Times rally's Python face (the `rally_swarm` package) in env-steps/s on the scene of peers.py:
the PettingZoo ParallelEnv at level "low" (random 2-D accelerations, a dict of actions per step, as
MPE2 is driven: sampled each step, and drawn beforehand) and VecEnv (one numpy array per call) at each batch size, on 1 and 2 threads.

Usage: rally_py.py GOOD OBSTACLES SECONDS BATCH...  -> one JSON line per measurement.
"""

import json
import sys
import time

import numpy as np

import rally_swarm
from peers import parallel_stepper, timed


def scene(good, obstacles):
    side = 2.0 * 10.0  # the default arena, as benches/compare.rs below 40 obstacles
    return [f"uav.count={good}", f"obstacles.density={obstacles / (side * side)}"]


def single(sets, seconds, predrawn=False):
    env = rally_swarm.parallel_env(set=sets, level="low")
    env.reset(seed=0)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(i)
    return timed(parallel_stepper(env, predrawn), seconds)


def vec(sets, seconds, batch, threads):
    v = rally_swarm.VecEnv(batch, set=sets, level="low", threads=threads)
    v.reset(0)
    rng = np.random.default_rng(0)
    m = 3.0

    def step():
        v.step(rng.uniform(-m, m, size=(batch, v.num_agents, 2)))
        return batch

    return timed(step, seconds)


def main():
    good, obstacles = int(sys.argv[1]), int(sys.argv[2])
    seconds = float(sys.argv[3])
    batches = [int(b) for b in sys.argv[4:]]
    sets = scene(good, obstacles)
    base = {"sim": "rally_swarm", "good": good, "obstacles": obstacles}
    rate = single(sets, seconds)
    print(json.dumps({**base, "mode": "pettingzoo", "batch": 1, "threads": 1, "env_steps_per_s": rate}), flush=True)
    rate = single(sets, seconds, predrawn=True)
    print(json.dumps({**base, "mode": "predrawn", "batch": 1, "threads": 1, "env_steps_per_s": rate}), flush=True)
    for threads in (1, 2):
        for b in batches:
            rate = vec(sets, seconds, b, threads)
            print(json.dumps({**base, "mode": "vecenv", "batch": b, "threads": threads, "env_steps_per_s": rate}),
                  flush=True)


if __name__ == "__main__":
    main()
