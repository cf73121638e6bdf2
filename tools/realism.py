#!/usr/bin/env python3
"""Side-by-side behaviour statistics of several datasets, as a Markdown table.

Usage: realism.py [--trajrobust BIN] LABEL=PATH[,PATH...] ...

Runs `trajrobust info --behaviour --json` on each dataset (shard files or
folders; a comma joins several into one column) and prints one table whose
columns are the datasets and whose rows are the statistics docs/datasets.md
("Behaviour statistics") defines: Waymo's trajectory-type buckets over all
targets, when turns begin, stops, junctions, and the vehicles' and
pedestrians' speed, acceleration and lane-offset quantiles.
"""
import json
import os
import subprocess
import sys

BUCKETS = ["stationary", "straight", "straight_left", "straight_right", "left_turn", "right_turn", "left_u_turn", "right_u_turn"]


def behaviour(binary, paths):
    out = subprocess.run([binary, "info", "--behaviour", "--json"] + paths, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def pct(part, whole):
    return "-" if not whole else f"{100.0 * part / whole:.1f}%"


def quantiles(stats, agent, key, qs):
    t = stats["by_type"].get(agent)
    if not t or not t[key]["samples"]:
        return "-"
    return " / ".join(f"{t[key][q]:.2f}" for q in qs)


def rows(stats):
    a = stats["all"]
    veh = stats["by_type"].get("vehicle", {})
    out = [("scenes", str(stats["scenes"])), ("targets", str(a["targets"]))]
    out += [(f"bucket: {b}", pct(a["trajectory_types"][b], a["targets"])) for b in BUCKETS]
    out += [
        ("turning (left, right, U-turns)", pct(a["turning"], a["targets"])),
        ("... turn begins after the current step", pct(a["turning_late"], a["turning"])),
        ("moving now: stop within 8 s", pct(a["stopping"], a["moving"])),
        ("... braking begins after the current step", pct(a["stopping_late"], a["stopping"])),
        ("moving now: stop at a stop sign or red signal", pct(a["stopping_at_control"], a["moving"])),
        ("through a junction", pct(a["through_junction"], a["targets"])),
        ("vehicles through a junction", pct(veh.get("through_junction", 0), veh.get("targets", 0))),
        ("vehicle speed m/s p25 / p50 / p95", quantiles(stats, "vehicle", "speed_mps", ["p25", "p50", "p95"])),
        ("vehicle accel m/s² p5 / p50 / p95", quantiles(stats, "vehicle", "accel_mps2", ["p5", "p50", "p95"])),
        ("vehicle lane offset m p50 / p75 / p95", quantiles(stats, "vehicle", "lane_offset_m", ["p50", "p75", "p95"])),
        ("pedestrian speed m/s p25 / p50 / p95", quantiles(stats, "pedestrian", "speed_mps", ["p25", "p50", "p95"])),
    ]
    return out


def main(argv):
    binary = os.environ.get("TRAJROBUST", "trajrobust")
    if len(argv) >= 2 and argv[0] == "--trajrobust":
        binary, argv = argv[1], argv[2:]
    if not argv or any("=" not in a for a in argv):
        sys.exit("usage: realism.py [--trajrobust BIN] LABEL=PATH[,PATH...] ...")
    columns = []
    for arg in argv:
        label, paths = arg.split("=", 1)
        try:
            columns.append((label, rows(behaviour(binary, paths.split(",")))))
        except subprocess.CalledProcessError as e:
            sys.exit(f"realism.py: {label}: {e.stderr.strip() or e}")
    print("| | " + " | ".join(label for label, _ in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for i, (name, _) in enumerate(columns[0][1]):
        print(f"| {name} | " + " | ".join(col[i][1] for _, col in columns) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
