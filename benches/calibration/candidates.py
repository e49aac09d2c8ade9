#!/usr/bin/env python3
"""The calibration screen's table (issue 33): every candidate reading of CIHRL's Eqs. 16 and 20
against CIHRL's Table IV, from the results.json of `rally experiment
configs/experiments/cihrl-candidates.toml` (arms named NET-NAV-FORM-AGG).

For each arm: the ratio rally / published of R_H, R_t, R_n, R_e and E under both readings of E
(per UAV: threat_time / N; swarm total: threat_time), and R_e per second in danger against
CIHRL's own constant (R_e / E). Prints a markdown table; standard library only.
"""
import json
import sys

# CIHRL, TNNLS 2025, Table IV (N = 8): R_H, R_t, R_n, R_e, E.
PUBLISHED = {
    "cihrl-consensus": (-281.56, 107.37, -327.27, -61.66, 4.46),
    "mappo": (-397.29, 54.33, -334.95, -116.68, 8.78),
}
N = 8


def main(path):
    with open(path) as f:
        report = json.load(f)
    print("| network | navigation | enemy form | enemy agents | R_H | R_t | R_n | R_e | E per UAV | E swarm | R_e / E (swarm) | CIHRL's R_e / E |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for arm in report["arms"]:
        name = arm["name"]
        net = "cihrl-consensus" if name.startswith("cihrl-consensus-") else "mappo"
        nav, form, agg = name[len(net) + 1:].split("-")
        m = {x["metric"]: x["mean"] for x in arm["metrics"]}
        pub = PUBLISHED[net]
        swarm = m["threat_time"]
        per_uav = swarm / N
        got = (m["reward"], m["r_completion"], m["r_navigation"], m["r_enemy"])
        ratios = [g / p for g, p in zip(got, pub)]
        const = -m["r_enemy"] / swarm if swarm > 0 else float("nan")
        print(
            f"| {net} | {nav} | {form} | {agg} | "
            + " | ".join(f"{r:.2f}" for r in ratios)
            + f" | {per_uav / pub[4]:.2f} | {swarm / pub[4]:.2f} | {const:.1f} | {-pub[3] / pub[4]:.1f} |"
        )


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: candidates.py runs/experiment-cihrl-candidates/results.json")
    main(sys.argv[1])
