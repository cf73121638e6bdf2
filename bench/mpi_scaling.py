#!/usr/bin/env python3
"""The same sweep at 1, 2 and 4 MPI ranks on this machine (docs/distributed.md).

Generates a dataset with a seed of its own, then runs the shipped int8 models
(cv, lstm, motioncnn, multipath) on the study's perturbations at each rank
count, one thread per rank, interleaved (1, 2, 4, 1, 2, 4, ...) so that a
noisy machine slows every count alike. Prints, per rank count, the median wall
time and its ratio to one rank, rank 0's wait for the other ranks' partial
results (the shares' imbalance), its merge time as a share of the sweep,
and the bytes each rank sent, as a share of the data it read. Checks that
every run wrote one process's bytes.

  make -f Makefile.ci bench-mpi [MPI_BENCH_FLAGS="--scale paper --repeats 3"]
  bench/mpi_scaling.py --cli build/bin/trajrobust [--scale small|paper] [--ranks 1,2,4]

Targets (issue 17): two ranks of one thread at least 1.85x one rank of one
thread; the merge under 2 % of the sweep at paper scale. The script prints
them beside the measured values; it does not fail on them (times are not
assertions).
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

SCALES = {"small": 1000, "paper": 8213}  # paper: the study's test split size (63,952 targets)
OUTPUTS = ("summary.json", "per_trajectory.csv", "histograms.csv", "table.md")


def mpirun(ranks):
    cmd = ["mpirun", "--oversubscribe", "--mca", "btl_vader_single_copy_mechanism", "none", "-n", str(ranks)]
    if os.geteuid() == 0:
        cmd.insert(1, "--allow-run-as-root")
    return cmd


def folder_bytes(path):
    return sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path) if f.endswith(".trs"))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cli", required=True, help="the trajrobust program, built with MPI")
    ap.add_argument("--scale", choices=sorted(SCALES), default="small")
    ap.add_argument("--scenes", type=int, help="scenes instead of the scale's (a quick trial)")
    ap.add_argument("--ranks", default="1,2,4")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="threads per rank")
    ap.add_argument("--work", help="folder for the dataset and runs (default: a temporary one)")
    a = ap.parse_args()
    ranks = [int(k) for k in a.ranks.split(",")]
    if ranks[0] != 1 or any(k < 1 for k in ranks):
        sys.exit("mpi_scaling.py: --ranks must start with 1 (every ratio is to one rank)")
    if a.repeats < 1:
        sys.exit("mpi_scaling.py: --repeats must be at least 1")
    if shutil.which("mpirun") is None:
        sys.exit("mpi_scaling.py: mpirun is not installed (make -f Makefile.ci test-mpi installs Open MPI)")
    work = a.work or tempfile.mkdtemp(prefix="trajrobust-mpi-bench-")
    os.makedirs(work, exist_ok=True)
    data = os.path.join(work, "data")
    scenes = a.scenes or SCALES[a.scale]
    if not os.path.isdir(data):
        subprocess.run([a.cli, "generate", "--out", data, "--scenes", str(scenes), "--seed", "917",
                        "--scenes-per-shard", "250", "--quiet"], check=True, stdout=subprocess.DEVNULL)
    data_bytes = folder_bytes(data)
    sweep = ["sweep", "--data", data, "--models", "cv,lstm,motioncnn,multipath",
             "--perturbations", "original,missing_road,late_detection,noisy_heading",
             "--threads", str(a.threads), "--no-plots", "--quiet"]
    walls = {k: [] for k in ranks}
    records = {k: [] for k in ranks}
    reference = None
    pair = []  # wall times of the two shares run as independent processes
    for rep in range(a.repeats):
        for k in ranks:
            out = os.path.join(work, f"run{k}")
            shutil.rmtree(out, ignore_errors=True)
            start = time.monotonic()
            r = subprocess.run(mpirun(k) + [a.cli] + sweep + ["--out", out], stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
            wall = time.monotonic() - start
            if r.returncode != 0:
                sys.exit(f"mpi_scaling.py: {k} ranks failed: {r.stderr.strip()}")
            walls[k].append(wall)
            with open(os.path.join(out, "run.json")) as f:
                records[k].append(json.load(f))
            files = {n: open(os.path.join(out, n), "rb").read() for n in OUTPUTS}
            if reference is None:
                reference = files
            elif files != reference:
                sys.exit(f"mpi_scaling.py: {k} ranks wrote other bytes than one rank")
            print(f"  repeat {rep + 1}, {k} rank(s): {wall:.1f} s", file=sys.stderr)
        if 2 in ranks and "mpi" in records[2][-1]:
            # The machine's own ceiling for two ranks: the same two shares run at
            # once as two independent one-process sweeps, no MPI between them.
            # Two cores that slow each other down (shared caches, memory, clock)
            # show here, apart from anything the distributed engine adds.
            plan = records[2][-1]["mpi"]["plan"]
            start = time.monotonic()
            procs = []
            for p in plan:
                if not p["shards"]:
                    continue
                out = os.path.join(work, f"pair{p['rank']}")
                shutil.rmtree(out, ignore_errors=True)
                files = ",".join(os.path.join(data, s) for s in p["shards"])
                cmd = [a.cli] + [files if x == data else x for x in sweep] + ["--out", out]
                procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
            for q in procs:
                _, err = q.communicate()
                if q.returncode != 0:
                    sys.exit(f"mpi_scaling.py: the independent pair failed: {err.strip()}")
            wall = time.monotonic() - start
            pair.append(wall)
            print(f"  repeat {rep + 1}, 2 independent processes: {wall:.1f} s", file=sys.stderr)
    run1 = records[1][0]
    trajectories = run1["trajectories"]
    print(f"mpi_scaling: {scenes} scenes, {trajectories} targets, cv+lstm+motioncnn+multipath (int8) x 4 inputs, "
          f"{a.threads} thread(s) per rank, {a.repeats} interleaved repeat(s), median wall time")
    # wait: rank 0 idle from the end of its own share until the last partial
    # arrived (the shares' imbalance); merge: decoding and merging them after.
    print(f"{'ranks':>5} {'wall s':>8} {'x 1 rank':>9} {'wait s':>8} {'merge s':>8} {'merge %':>8} {'max bytes sent':>15} {'% of its data':>14}")
    base = statistics.median(walls[1])
    for k in ranks:
        wall = statistics.median(walls[k])
        merge = statistics.median(rec.get("mpi", {}).get("merge_seconds", 0.0) for rec in records[k])
        wait = statistics.median(rec.get("mpi", {}).get("wait_seconds", 0.0) for rec in records[k])
        sent, share = 0, 0.0
        if "mpi" in records[k][0]:
            for p in records[k][0]["mpi"]["plan"]:
                if p["bytes_sent"] > sent:
                    sent = p["bytes_sent"]
                    mine = sum(os.path.getsize(os.path.join(data, s)) for s in p["shards"])
                    share = 100.0 * sent / mine if mine else 0.0
        print(f"{k:>5} {wall:>8.1f} {base / wall:>8.2f}x {wait:>8.3f} {merge:>8.3f} {100.0 * merge / wall:>7.2f}% {sent:>15,} {share:>13.2f}%")
    # busiest: the slowest rank's own share (sweep, before the merge); work: all
    # ranks' share seconds over one rank's, how much the same work grew.
    print(f"{'ranks':>5} {'busiest rank s':>15} {'work x 1 rank':>14}")
    def share_seconds(rec):  # one process (no "mpi" record): its whole sweep
        return [p.get("seconds", 0.0) for p in rec["mpi"]["plan"]] if "mpi" in rec else [rec["seconds"]]
    base_work = statistics.median(sum(share_seconds(rec)) for rec in records[1])
    for k in ranks:
        busiest = statistics.median(max(share_seconds(rec)) for rec in records[k])
        work_k = statistics.median(sum(share_seconds(rec)) for rec in records[k])
        print(f"{k:>5} {busiest:>15.1f} {work_k / base_work if base_work else 0.0:>13.2f}x")
    if 2 in walls:
        print(f"2 ranks x {a.threads} thread: {base / statistics.median(walls[2]):.2f}x one rank (target: at least 1.85x)")
    if pair:
        print(f"2 independent processes on the same two shares, at once: {base / statistics.median(pair):.2f}x one rank "
              f"(the machine's ceiling for 2 ranks); 2 ranks reach {statistics.median(pair) / statistics.median(walls[2]):.2f}x of it")
    worst = max(100.0 * statistics.median(rec.get("mpi", {}).get("merge_seconds", 0.0) for rec in records[k]) /
                statistics.median(walls[k]) for k in ranks)
    print(f"merge: at most {worst:.2f}% of the sweep (target at paper scale: under 2%); data {data_bytes:,} bytes")
    if not a.work:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
