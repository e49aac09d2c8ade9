"""Prints the comparison table (Markdown) from the JSON lines of peers.py, the rally bench and
rally_py.py: env-steps/s of each, and rally's full step (mid layer + safety filter) over each."""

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
    mpe2 = next((r["env_steps_per_s"] for r in rows if r["sim"] == "mpe2" and "mode" not in r), None)
    print("| simulator | batch | env-steps/s | rally full step / this | this / MPE2 |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for r in rows:
        if r["sim"] == "rally":
            name = names.get(r["mode"], r["mode"])
        elif r["sim"] == "rally_swarm":
            name = {
                "pettingzoo": "rally_swarm from Python: PettingZoo parallel API, level low (full step)",
                "predrawn": "rally_swarm, PettingZoo API, actions drawn beforehand",
                "vecenv": f"rally_swarm.VecEnv from Python, level low, {r['threads']} thread(s)",
            }[r["mode"]]
        else:
            name = {"mpe2": "MPE2 simple_tag (PettingZoo parallel API)", "vmas": "VMAS simple_tag (torch CPU)"}[r["sim"]]
            if r.get("mode") == "predrawn":
                name = "MPE2 simple_tag, actions drawn beforehand"
        rate = r["env_steps_per_s"]
        vs = f"{rate / mpe2:,.1f}x" if mpe2 else ""
        print(f"| {name} | {r['batch']} | {rate:,.0f} | {full / rate:,.1f}x | {vs} |")


if __name__ == "__main__":
    main()
