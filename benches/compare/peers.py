"""Times MPE2 and VMAS `simple_tag` with random actions, in env-steps/s (one env-step = one
environment advanced by one step; a VMAS batch of B environments counts B env-steps per call).

Usage: peers.py GOOD ADVERSARIES OBSTACLES SECONDS BATCH...  -> one JSON line per measurement.
Each timing runs for at least SECONDS of wall clock after a warm-up, resetting at episode end.
"""

import json
import sys
import time


def timed(step, seconds):
    """Calls step() (returns env-steps done) until `seconds` passed; returns env-steps/s."""
    for _ in range(20):
        step()
    done, start = 0, time.perf_counter()
    while True:
        done += step()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return done / elapsed


def mpe2(good, adversaries, obstacles, seconds):
    from mpe2 import simple_tag_v4

    env = simple_tag_v4.parallel_env(
        num_good=good, num_adversaries=adversaries, num_obstacles=obstacles,
        max_cycles=1000, continuous_actions=True,
    )
    env.reset(seed=0)
    for a in env.possible_agents:
        env.action_space(a).seed(0)
    spaces = {a: env.action_space(a) for a in env.possible_agents}

    def step():
        if not env.agents:
            env.reset()
        env.step({a: spaces[a].sample() for a in env.agents})
        return 1

    return timed(step, seconds)


def vmas(good, adversaries, obstacles, seconds, batch):
    import torch
    import vmas as v

    torch.manual_seed(0)
    env = v.make_env(
        scenario="simple_tag", num_envs=batch, device="cpu", continuous_actions=True, seed=0,
        max_steps=None, num_good_agents=good, num_adversaries=adversaries, num_landmarks=obstacles,
    )
    env.reset()
    agents = env.agents

    def step():
        env.step([env.get_random_action(a) for a in agents])
        return batch

    return timed(step, seconds)


def main():
    good, adversaries, obstacles = (int(x) for x in sys.argv[1:4])
    seconds = float(sys.argv[4])
    batches = [int(b) for b in sys.argv[5:]]
    import torch

    torch.set_num_threads(1)
    scene = {"good": good, "adversaries": adversaries, "obstacles": obstacles}
    rate = mpe2(good, adversaries, obstacles, seconds)
    print(json.dumps({"sim": "mpe2", "batch": 1, **scene, "env_steps_per_s": rate}), flush=True)
    for b in batches:
        rate = vmas(good, adversaries, obstacles, seconds, b)
        print(json.dumps({"sim": "vmas", "batch": b, **scene, "env_steps_per_s": rate}), flush=True)


if __name__ == "__main__":
    main()
