#!/bin/bash
# Slurm job array over one sweep spec. Every array task runs the points whose index
# is TASK mod COUNT (pshell sweep --part), on all its ranks in groups of
# RANKS_PER_RUN; tasks share the output folder (one file per point, written
# atomically), so any task can be re-submitted and only resumes what is missing.
#
#   sbatch --array=0-24 --ntasks=8 --export=ALL,SPEC=jobs/full.toml jobs/slurm_sweep.sbatch
#
# or jobs/submit_slurm.sh, which also queues the final merge. 175 points of full.toml
# over 25 tasks x 8 ranks: 7 points per task, 1 per rank (~5 min each at level 5).
#SBATCH --job-name=pshell-sweep
#SBATCH --ntasks=8
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=3G
#SBATCH --time=01:00:00
#SBATCH --output=pshell-sweep-%A_%a.log
set -euo pipefail
SPEC="${SPEC:?set SPEC to the sweep spec}"
K="${RANKS_PER_RUN:-1}"
PSHELL="${PSHELL:-pshell}"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
# --resume: tasks run concurrently into one folder; a task only skips what is done
srun "$PSHELL" sweep "$SPEC" --ranks-per-run "$K" --resume \
    --part "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}" ${OUT:+--out "$OUT"}
