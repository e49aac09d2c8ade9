#!/usr/bin/env python3
"""The distillation study's table (the paper's Fig. FT and its AIT / memory table at small scale).

Reads the run directories of `rally eval` (results.json and llm.json) for the arms of one study
run on the same seeds -- e.g. the rules teacher, the base model and the fine-tuned student -- and
prints a markdown report:

* the episode return per arm: mean and 95% CI (Student's t over episodes), and the paired
  difference against each arm named by --pair, over the seeds both arms ran (common random
  numbers);
* per stage: the share of answers with a legal goal, and the share that names the rules
  teacher's goal for the same call (llm.json's `teacher`), pooled over calls, with 95% Wilson
  intervals over calls (calls of one round are not independent: read them as a lower bound on
  the uncertainty);
* AIT per call and per decision round, completion tokens per call, and the memory footprint.

Usage: report.py --arm teacher=DIR --arm base=DIR --arm student=DIR \
                 [--pair student:base --pair student:teacher] [--json OUT.json]
Only the standard library: it runs from any Python 3.9+.
"""

import argparse
import json
import math
import os
import sys

# Two-sided 95% quantiles of Student's t for 1..30 degrees of freedom; 1.96 beyond.
T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042]


def ci(values):
    """(mean, half-width of the 95% CI or None for fewer than two values)."""
    n = len(values)
    if n == 0:
        return float("nan"), None
    mean = sum(values) / n
    if n < 2:
        return mean, None
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    t = T975[n - 2] if n - 1 <= len(T975) else 1.96
    return mean, t * math.sqrt(var / n)


def fmt(mean, half, digits=1):
    if half is None:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def load(arg):
    name, _, path = arg.partition("=")
    if not name or not path:
        sys.exit(f"report.py: --arm {arg!r}: want NAME=RUN_DIR")
    try:
        with open(os.path.join(path, "results.json")) as f:
            results = json.load(f)
        with open(os.path.join(path, "llm.json")) as f:
            llm = json.load(f)
    except (OSError, ValueError) as e:
        sys.exit(f"report.py: --arm {name}: {e}")
    return name, results, llm


def wilson(k, n, z=1.96):
    """The (low, high) 95% Wilson interval of k successes in n calls, or None."""
    if n == 0:
        return None
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def share(num, den):
    return float("nan") if den == 0 else num / den


def stage_figures(llm_total, stage):
    """Pooled legal share and teacher agreement of one stage, with Wilson intervals over calls."""
    s = llm_total.get("stages", {}).get(stage, {})
    teacher = s.get("teacher") or {}
    calls, parsed = s.get("calls", 0), s.get("parsed", 0)
    compared, agree = teacher.get("compared", 0), teacher.get("agree", 0)
    return {
        "calls": calls,
        "legal": share(parsed, calls),
        "legal_ci": wilson(parsed, calls),
        "compared": compared,
        "agree": share(agree, compared),
        "agree_ci": wilson(agree, compared),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", action="append", required=True, help="NAME=RUN_DIR (repeatable, in table order)")
    ap.add_argument("--pair", action="append", default=[], help="A:B, the paired difference A - B of the return")
    ap.add_argument("--json", help="also write the figures as JSON here")
    args = ap.parse_args()
    arms = [load(a) for a in args.arm]
    by_name = {name: (results, llm) for name, results, llm in arms}
    out = {"arms": {}, "pairs": []}
    lines = ["| arm | episodes | return (mean ± 95% CI) | stage-1 legal | stage-2 legal | stage-1 = teacher | "
             "stage-2 = teacher | AIT / call (s) | AIT / round (s) | tokens / call | model MB | RSS growth MB |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, results, llm in arms:
        eps = results["episodes"]
        ret = ci([e["reward"] for e in eps])
        total = llm["total"]
        st = {stage: stage_figures(total, stage) for stage in ("init", "cons")}
        calls = total.get("calls", 0)
        tokens = share(total.get("completion_tokens", 0), calls)
        mem = llm.get("memory") or {}
        fig = {
            "episodes": len(eps), "return_mean": ret[0], "return_ci95": ret[1], "stages": st,
            "ait_call_s": llm.get("ait_call_s"), "ait_round_s": llm.get("ait_round_s"),
            "completion_tokens_per_call": tokens, "model_mb": mem.get("model_mb"),
            "weights_mb": (mem.get("weights_bytes") or 0) / 1e6 or None, "rss_growth_mb": mem.get("rss_growth_mb"),
        }
        out["arms"][name] = fig

        def pct(x, interval):
            if x != x:  # NaN: nothing to show
                return "-"
            lo_hi = f" [{100 * interval[0]:.0f}, {100 * interval[1]:.0f}]" if interval else ""
            return f"{100 * x:.1f}%{lo_hi}"

        def num(x, d=2):
            return "-" if x is None else f"{x:.{d}f}"

        lines.append(
            f"| {name} | {len(eps)} | {fmt(*ret)} | {pct(st['init']['legal'], st['init']['legal_ci'])} | "
            f"{pct(st['cons']['legal'], st['cons']['legal_ci'])} | {pct(st['init']['agree'], st['init']['agree_ci'])} | "
            f"{pct(st['cons']['agree'], st['cons']['agree_ci'])} | {num(fig['ait_call_s'])} | {num(fig['ait_round_s'])} | "
            f"{num(tokens, 0) if tokens == tokens else '-'} | {num(fig['model_mb'], 0)} | {num(fig['rss_growth_mb'], 0)} |")
    lines += ["", "| paired difference of the return | pairs | mean diff ± 95% CI | significant |", "|---|---:|---:|---|"]
    for p in args.pair:
        a, _, b = p.partition(":")
        if a not in by_name or b not in by_name:
            sys.exit(f"report.py: --pair {p!r}: both arms must be given with --arm")
        ra = {e["seed"]: e["reward"] for e in by_name[a][0]["episodes"]}
        rb = {e["seed"]: e["reward"] for e in by_name[b][0]["episodes"]}
        common = sorted(set(ra) & set(rb))  # an arm cut short pairs on the seeds both ran
        if not common:
            sys.exit(f"report.py: --pair {p}: the arms share no seed")
        mean, half = ci([ra[s] - rb[s] for s in common])
        sig = "-" if half is None else ("yes" if abs(mean) > half else "no")
        out["pairs"].append({"a": a, "b": b, "pairs": len(common), "mean_diff": mean, "ci95": half})
        lines.append(f"| {a} - {b} | {len(common)} | {fmt(mean, half)} | {sig} |")
    print("\n".join(lines))
    if args.json:
        tmp = args.json + ".partial"
        with open(tmp, "w") as f:
            json.dump(out, f, indent=2, allow_nan=True)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
