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


def pool(spaces, n=1000):
    """n action dicts drawn beforehand, so that a timing counts the env, not gymnasium's sample()."""
    return [{a: s.sample() for a, s in spaces.items()} for _ in range(n)]


def parallel_stepper(env, predrawn):
    """One step of a PettingZoo ParallelEnv with random actions (reset at episode end): sampled
    from its action spaces each step, or taken from a pool drawn beforehand; returns 1."""
    spaces = {a: env.action_space(a) for a in env.possible_agents}
    drawn = pool(spaces) if predrawn else None
    k = [0]

    def step():
        if not env.agents:
            env.reset()
        if drawn is None:
            env.step({a: spaces[a].sample() for a in env.agents})
        else:
            k[0] = (k[0] + 1) % len(drawn)
            env.step(drawn[k[0]])
        return 1

    return step


def mpe2(good, adversaries, obstacles, seconds, predrawn=False):
    from mpe2 import simple_tag_v4

    env = simple_tag_v4.parallel_env(
        num_good=good, num_adversaries=adversaries, num_obstacles=obstacles,
        max_cycles=1000, continuous_actions=True,
    )
    env.reset(seed=0)
    for a in env.possible_agents:
        env.action_space(a).seed(0)
    return timed(parallel_stepper(env, predrawn), seconds)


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
    rate = mpe2(good, adversaries, obstacles, seconds, predrawn=True)
    print(json.dumps({"sim": "mpe2", "mode": "predrawn", "batch": 1, **scene, "env_steps_per_s": rate}), flush=True)
    for b in batches:
        rate = vmas(good, adversaries, obstacles, seconds, b)
        print(json.dumps({"sim": "vmas", "batch": b, **scene, "env_steps_per_s": rate}), flush=True)


if __name__ == "__main__":
    main()
