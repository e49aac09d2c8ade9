#!/usr/bin/env python3
"""Table IV of the calibration (issue 33) as markdown, from the results.json of `rally experiment
configs/experiments/cihrl-table4.toml`: per method and column the published value, the mean over
the training runs with its 95% CI over the runs and every run's value, the ratio rally /
published and whether it misses by more than 25%; then the CI-HRL - MAPPO difference paired by
training run, and each arm's targets completed and time in danger. Standard library only."""
import json
import sys

NAMES = [("reward", "R_H"), ("r_completion", "R_t"), ("r_navigation", "R_n"), ("r_enemy", "R_e"), ("danger_time", "E (s, swarm)")]


def fmt(x):
    return f"{x:,.0f}" if abs(x) >= 100 else f"{x:,.2f}"


def main(path):
    r = json.load(open(path))
    refs = {(x["arm"], x["metric"]): x for x in r.get("references", [])}
    arms = {a["name"]: a for a in r["arms"]}
    within = 0
    print("| figure | method | published | rally, mean over runs [95% CI] | the runs | ratio | > 25%? |")
    print("|---|---|---:|---|---|---:|---|")
    for metric, label in NAMES:
        for arm, method in (("cihrl-consensus", "CI-HRL"), ("mappo", "MAPPO")):
            a = arms[arm]
            m = next(x for x in a["metrics"] if x["metric"] == metric)
            ref = refs[(arm, metric)]
            lo, hi = m["ci95_low"], m["ci95_high"]
            ci = f"[{fmt(lo)}, {fmt(hi)}]" if lo is not None else ""
            runs = ", ".join(fmt(v) for v in a["values"][metric])
            ratio = ref["ratio"]
            miss = abs(ratio - 1.0) > 0.25
            within += not miss
            print(f"| {label} | {method} | {fmt(ref['published'])} | {fmt(m['mean'])} {ci} | {runs} | {ratio:.2f} | {'yes' if miss else 'no'} |")
    print(f"\n{within} of 10 within 25%.\n")
    for p in r["paired"]:
        if p["arm"] == "cihrl-consensus" and p["metric"] in ("reward", "r_enemy", "r_completion", "r_navigation"):
            lo, hi = p["ci95_low"], p["ci95_high"]
            ci = f" [{fmt(lo)}, {fmt(hi)}]" if lo is not None else ""
            print(f"- CI-HRL - MAPPO, {p['metric']}: {fmt(p['mean'])}{ci} ({p['pairs']} pairs of runs)")
    for arm in ("cihrl-consensus", "mappo"):
        a = arms[arm]
        get = lambda k: next(x for x in a["metrics"] if x["metric"] == k)["mean"]
        print(f"- {arm}: targets completed {get('targets_completed'):.2f} per episode, swarm time in danger {get('danger_time'):.1f} s, per-agent return {get('reward_per_agent'):.1f}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: table4.py runs/experiment-cihrl-table4/results.json")
    main(sys.argv[1])
