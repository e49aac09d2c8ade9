"""Prints the comparison table (Markdown) from the JSON lines of peers.py and the rally bench:
env-steps/s of each, and rally's full step (mid layer + safety filter) over each peer."""

import json
import sys


def main():
    rows = [json.loads(line) for path in sys.argv[1:] for line in open(path) if line.strip()]
    full = next(r["env_steps_per_s"] for r in rows if r["sim"] == "rally" and r["mode"] == "full")
    names = {
        "world": "rally world step (random accelerations, point mass + rapier, observations)",
        "mid": "rally step: mid layer + greedy pursuer + reward, no safety filter",
        "full": "rally step: mid layer + CBF-QP safety filter (default)",
    }
    print("| simulator | batch | env-steps/s | rally full step / this |")
    print("| --- | ---: | ---: | ---: |")
    for r in rows:
        if r["sim"] == "rally":
            name = names.get(r["mode"], r["mode"])
        else:
            name = {"mpe2": "MPE2 simple_tag (PettingZoo parallel API)", "vmas": "VMAS simple_tag (torch CPU)"}[r["sim"]]
        rate = r["env_steps_per_s"]
        print(f"| {name} | {r['batch']} | {rate:,.0f} | {full / rate:,.1f}x |")


if __name__ == "__main__":
    main()
