#!/bin/bash
# A distributed WOMD import as a Slurm batch job (docs/distributed.md): the
# ranks frame the TFRecord files between them, then decode and write the
# shards by a plan; the shards are one process's whatever the node count.
#   IN=/shared/womd/scenario/training OUT=/shared/womd-train sbatch tools/slurm/import.sbatch
# IN (one or more files or folders, space-separated) and OUT must be on a file
# system every node sees at the same paths: every rank reads records from any
# input file and writes its shards into rank 0's partial folder beside OUT.
# Each rank decodes on its node's cores (TBB sees the CPUs Slurm gives it).
#SBATCH --job-name=trajrobust-import
#SBATCH --nodes=8
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=32
#SBATCH --time=04:00:00
#SBATCH --output=trajrobust-import-%j.log
set -euo pipefail
: "${IN:?set IN to the TFRecord files or folders}"
: "${OUT:?set OUT to the dataset folder to write}"
SCENES_PER_SHARD=${SCENES_PER_SHARD:-250}
# SKIP_BAD=1 lists bad records and goes on; unset, the first bad record ends the job.
skip=()
[ -z "${SKIP_BAD:-}" ] || skip=(--skip-bad)

# As in sweep.sbatch: srun through PMIx, or `mpirun --map-by ppr:1:node
# --bind-to none trajrobust import-womd ...` inside the allocation.
# shellcheck disable=SC2086  # IN is a list of paths
srun --mpi=pmix --cpu-bind=none \
  trajrobust import-womd $IN --out "$OUT" --scenes-per-shard "$SCENES_PER_SHARD" "${skip[@]}"
