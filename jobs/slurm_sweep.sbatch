#!/bin/bash
# Slurm job array over one sweep spec. Every array task runs the points whose index
# is TASK mod COUNT (pshell sweep --part), on all its ranks in groups of
# RANKS_PER_RUN; tasks share the output folder (one file per point, written
# atomically), so any task can be re-submitted and only resumes what is missing.
#
#   sbatch --array=0-24 --ntasks=8 --export=ALL,SPEC=jobs/full.toml,PARTS=25 \
#       jobs/slurm_sweep.sbatch
#
# or jobs/submit_slurm.sh, which also queues the final merge. PARTS is the number of
# parts the points are dealt into (default: highest array index + 1); keep it when
# re-submitting some tasks only (--array=3,17). Tasks do not merge; the merge job
# (pshell sweep SPEC --merge-only) does. 175 points of full.toml over 25 tasks x 8 ranks:
# 7 points per task, at most one per rank.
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
PARTS="${PARTS:-$((SLURM_ARRAY_TASK_MAX + 1))}"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
# result files are read while other tasks write theirs: no HDF5 locks on NFS/Lustre
export HDF5_USE_FILE_LOCKING=FALSE
# --resume: a re-submitted task skips what is done
srun "$PSHELL" sweep "$SPEC" --ranks-per-run "$K" --resume \
    --part "${SLURM_ARRAY_TASK_ID}/${PARTS}" ${OUT:+--out "$OUT"}
