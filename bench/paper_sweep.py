#!/usr/bin/env python3
"""The paper-scale sweep as a new user runs it, against the machine's compute floor (issue 18).

Generates the study's test-split size (8,213 scenes, 250 a shard) with a seed of
its own, then runs the command the study's Table 1 needs, with the shipped int8
models on every core:

  trajrobust sweep --data D --models cv,lstm,motioncnn,multipath \\
      --perturbations original,missing_road,late_detection,noisy_heading --out R

Prints, over the repeats, the median wall time with each run's, the peak RSS,
and the ratio to the compute floor: the multiply-accumulates the sweep cannot
skip, over the int8 peak of the cores used, both from `trajrobust info
--compute` (the models' MACs per target from their shapes; the peak measured by
the probe of the best int8 sequence the CPU has, vpdpbusd on AVX-512 VNNI or
vpmaddubsw + vpmaddwd on AVX2, on as many threads at once). A model counts once for each
input it must run on: the original, and each perturbation summary.json says
it reads (`model_uses_perturbed_input`; the others are copied). MultiPath++'s
MACs depend on each scene's sets and are not counted, so the floor is a lower
bound. Target: at most 60 s. Times are printed, never asserted.

--reference PROGRAM runs the same sweep with another build (an earlier
commit's, say) in turn with --cli's, repeat by repeat, checks that both write
the same per_trajectory.csv, and prints the ratio of the median walls.

  make -f Makefile.ci bench-paper [PAPER_BENCH_FLAGS="--repeats 3"]
  bench/paper_sweep.py --cli build/bin/trajrobust [--repeats 3] [--threads 2] [--scenes N] [--reference OLD]
"""
import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

MODELS = "cv,lstm,motioncnn,multipath"
PERTURBATIONS = "original,missing_road,late_detection,noisy_heading"
SEED = 1823  # this benchmark's own: no model was trained or tested on it


def timed(cmd):
    """Runs cmd; returns (wall seconds, peak RSS in bytes) of that child alone."""
    start = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - start
    err = proc.stderr.read()
    proc.stderr.close()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        sys.exit(f"paper_sweep.py: {' '.join(cmd[:2])} failed: {err.strip()}")
    return wall, usage.ru_maxrss * 1024


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cli", required=True, help="the trajrobust program")
    ap.add_argument("--scenes", type=int, default=8213, help="scenes (default: the study's test split size)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--work", help="folder for the dataset and runs (default: a temporary one)")
    ap.add_argument("--reference", help="another trajrobust program to run the same sweep with, in turn")
    a = ap.parse_args()
    if a.repeats < 1 or a.threads < 1 or a.scenes < 1:
        sys.exit("paper_sweep.py: --repeats, --threads and --scenes must be at least 1")
    work = a.work or tempfile.mkdtemp(prefix="trajrobust-paper-bench-")
    os.makedirs(work, exist_ok=True)
    data, out = os.path.join(work, "data"), os.path.join(work, "run")
    if not os.path.isdir(data):
        subprocess.run([a.cli, "generate", "--out", data, "--scenes", str(a.scenes), "--seed", str(SEED),
                        "--scenes-per-shard", "250", "--quiet"], check=True, stdout=subprocess.DEVNULL)
    def sweep(cli, dest):
        return [cli, "sweep", "--data", data, "--models", MODELS, "--perturbations", PERTURBATIONS,
                "--threads", str(a.threads), "--no-plots", "--quiet", "--out", dest]
    ref_out = os.path.join(work, "reference")
    walls, rss, ref_walls = [], [], []
    for rep in range(a.repeats):
        shutil.rmtree(out, ignore_errors=True)
        wall, peak = timed(sweep(a.cli, out))
        walls.append(wall)
        rss.append(peak)
        print(f"  repeat {rep + 1}: {wall:.1f} s, peak RSS {peak / 2**20:.0f} MiB", file=sys.stderr)
        if a.reference:
            shutil.rmtree(ref_out, ignore_errors=True)
            ref_walls.append(timed(sweep(a.reference, ref_out))[0])
            print(f"  repeat {rep + 1}, reference: {ref_walls[-1]:.1f} s", file=sys.stderr)
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    compute = json.loads(subprocess.run([a.cli, "info", "--compute", "--json", "--threads", str(a.threads)],
                                        check=True, capture_output=True, text=True).stdout)
    targets = summary["trajectories"]
    runs = {}  # model -> inputs it must run on
    for r in summary["results"]:
        if r["perturbation"] == "original" or r["model_uses_perturbed_input"]:
            runs[r["model"]] = runs.get(r["model"], 0) + 1
    macs = sum(compute["macs_per_target"].get(m, 0) * n * targets for m, n in runs.items())
    peak = compute["int8_peak_macs_per_second"]
    wall = statistics.median(walls)
    print(f"paper_sweep: {a.scenes} scenes (seed {SEED}), {targets} targets, {MODELS} (int8) x {PERTURBATIONS}, "
          f"{a.threads} thread(s), {a.repeats} repeat(s)")
    print(f"wall: median {wall:.1f} s ({', '.join(f'{w:.1f}' for w in walls)}); target at most 60 s")
    print(f"peak RSS: {max(rss) / 2**20:.0f} MiB (max over the repeats)")
    print("inputs each model runs on: " + ", ".join(f"{m} {n}" for m, n in runs.items()))
    if peak > 0:
        floor = macs / peak
        print(f"compute floor: {macs / 1e12:.2f} T MACs (MultiPath++ not counted) / {peak / 1e9:.0f} GMAC/s int8 peak "
              f"on {a.threads} thread(s) = {floor:.1f} s; wall / floor = {wall / floor:.2f}x")
    else:
        print(f"compute floor: not measured (no int8 peak probe for this CPU); {macs / 1e12:.2f} T MACs")
    if a.reference:
        with open(os.path.join(out, "per_trajectory.csv"), "rb") as f, open(os.path.join(ref_out, "per_trajectory.csv"), "rb") as g:
            same = f.read() == g.read()
        ref = statistics.median(ref_walls)
        print(f"reference {a.reference}: median {ref:.1f} s ({', '.join(f'{w:.1f}' for w in ref_walls)}); "
              f"this / reference = {wall / ref:.3f}x; per_trajectory.csv {'identical' if same else 'DIFFERS'}")
    else:
        print("reference path: none given (--reference PROGRAM)")
    if not a.work:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
