#!/usr/bin/env python3
"""Compares two sweep runs of the same data and models (fp32 and int8, say):
per model and perturbation, minADE in each, the relative change, and the
change of the per-trajectory delta distribution (median, quartiles).
Prints a Markdown table; exits 1 if any |relative change| exceeds --bound.

usage: compare_precision.py RUN_FP32 RUN_INT8 [--bound 0.01]
"""
import json
import sys


def load(run):
    with open(run + "/summary.json") as f:
        return {(r["model"], r["perturbation"]): r for r in json.load(f)["results"]}


def main(argv):
    args = [a for a in argv[1:] if not a.startswith("--")]
    bound = 0.01
    if "--bound" in argv:
        bound = float(argv[argv.index("--bound") + 1])
        args.remove(argv[argv.index("--bound") + 1])
    if len(args) != 2:
        sys.exit(__doc__)
    a, b = load(args[0]), load(args[1])
    if a.keys() != b.keys():
        sys.exit("compare_precision.py: the runs hold different models or perturbations")
    print("| model | perturbation | minADE fp32 | minADE int8 | relative change | median Δ fp32 | median Δ int8 | change of median Δ |")
    print("|---|---|---|---|---|---|---|---|")
    worst, worst_median = 0.0, (0.0, None)
    for key in a:
        x, y = a[key], b[key]
        rel = (y["min_ade"] - x["min_ade"]) / x["min_ade"]
        worst = max(worst, abs(rel))
        dm = y["median_delta"] - x["median_delta"]
        if abs(dm) >= abs(worst_median[0]):
            worst_median = (dm, key)
        print(f"| {key[0]} | {key[1]} | {x['min_ade']:.4f} | {y['min_ade']:.4f} | {100 * rel:+.2f}% | "
              f"{x['median_delta']:.4f} | {y['median_delta']:.4f} | {dm:+.4f} m |")
    print(f"\nlargest |relative change| of minADE: {100 * worst:.2f}% (bound {100 * bound:.1f}%); "
          f"largest change of median Δ: {worst_median[0]:+.4f} m ({worst_median[1][0]}, {worst_median[1][1]})")
    return 1 if worst > bound else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
