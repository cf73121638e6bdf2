#!/usr/bin/env python3
"""Density plots of the per-trajectory minADE change, like the study's Figure 3.

Reads RUN/summary.json (the histogram counts, median and quartiles the engine
computed) and writes RUN/density_delta.png: one panel per model (rows) and
perturbation (columns), the density of delta = perturbed - original over
[-2, 2] m, the median as a solid line and the quartiles as dashed lines, and the
share of trajectories that got better.

usage: plot_density.py RUN
"""
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(run):
    with open(os.path.join(run, "summary.json")) as f:
        summary = json.load(f)
    results = [r for r in summary["results"] if r["perturbation"] != "original"]
    models = list(dict.fromkeys(r["model"] for r in results))
    perts = list(dict.fromkeys(r["perturbation"] for r in results))
    if not results:
        sys.exit("plot_density.py: no perturbed results to plot")
    fig, axes = plt.subplots(len(models), len(perts), figsize=(3.6 * len(perts), 2.6 * len(models)),
                             squeeze=False, sharex=True)
    for r in results:
        ax = axes[models.index(r["model"])][perts.index(r["perturbation"])]
        h = r["histogram"]
        counts, lo, w = h["counts"], h["bin_lo"], h["bin_width"]
        total = r["count"] or 1
        centers = [lo + (i + 0.5) * w for i in range(len(counts))]
        density = [c / (total * w) for c in counts]
        ax.fill_between(centers, density, step="mid", alpha=0.35, color="C0")
        ax.step(centers, density, where="mid", color="C0", linewidth=0.8)
        for key, style in (("median_delta", "-"), ("p25_delta", "--"), ("p75_delta", "--")):
            if r[key] is not None:
                ax.axvline(r[key], color="C3", linestyle=style, linewidth=1.0)
        out = h["underflow"] + h["overflow"]
        note = f"n={r['count']}  improved {100 * (r['share_improved'] or 0):.1f}%"
        if out:
            note += f"\n{out} outside [-2, 2] m"
        ax.text(0.02, 0.97, note, transform=ax.transAxes, va="top", fontsize=7)
        ax.set_title(f"{r['model']} / {r['perturbation']}", fontsize=9)
        ax.set_xlim(-2, 2)
    for ax in axes[-1]:
        ax.set_xlabel("Δ minADE per trajectory (m)")
    for row in axes:
        row[0].set_ylabel("density")
    fig.tight_layout()
    tmp = os.path.join(run, ".density_delta.tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, os.path.join(run, "density_delta.png"))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
