#!/bin/bash
# A distributed sweep as a Slurm batch job (docs/distributed.md): one rank per
# node, each using its node's cores through TBB (--threads), MPI between nodes.
#   DATA=/shared/womd-val OUT=/shared/runs/val sbatch tools/slurm/sweep.sbatch
# DATA must hold the same shards on every node (a shared file system, or a copy
# per node at the same path: the ranks check they agree before any work). OUT
# is written by rank 0 alone, on its node.
#SBATCH --job-name=trajrobust-sweep
#SBATCH --nodes=8
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=32
#SBATCH --time=02:00:00
#SBATCH --output=trajrobust-sweep-%j.log
set -euo pipefail
: "${DATA:?set DATA to the shard folder}"
OUT=${OUT:-runs/sweep-$SLURM_JOB_ID}
MODELS=${MODELS:-cv,lstm,motioncnn,multipath}
PERTURBATIONS=${PERTURBATIONS:-original,missing_road,late_detection,noisy_heading}

# srun starts the ranks through PMIx (Debian's Open MPI is built with it; Slurm
# must be too: srun --mpi=list shows it). Where it is not, `mpirun` inside the
# allocation reads the node list from Slurm instead:
#   mpirun --map-by ppr:1:node --bind-to none trajrobust sweep ...
srun --mpi=pmix --cpu-bind=none \
  trajrobust sweep --data "$DATA" --models "$MODELS" --perturbations "$PERTURBATIONS" \
  --threads "$SLURM_CPUS_PER_TASK" --no-plots --out "$OUT"
