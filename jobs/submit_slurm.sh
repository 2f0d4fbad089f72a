#!/usr/bin/env bash
# Submit a sweep as a Slurm job array and its merge, which runs when every task has
# ended (afterany: failed points are merged too, as failed).
#
#   jobs/submit_slurm.sh SPEC.toml [TASKS [RANKS_PER_TASK]]
set -euo pipefail
spec="${1:?usage: $0 SPEC.toml [TASKS [RANKS_PER_TASK]]}"
tasks="${2:-25}"
ntasks="${3:-8}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
array=$(sbatch --parsable --array="0-$((tasks - 1))" --ntasks="$ntasks" \
    --export=ALL,SPEC="$spec",PARTS="$tasks" "$here/slurm_sweep.sbatch")
array="${array%%;*}"   # --parsable prints "id;cluster" on multi-cluster sites
sbatch --dependency="afterany:${array}" --ntasks=1 --time=00:10:00 \
    --job-name=pshell-merge --output=pshell-merge-%j.log \
    --wrap="HDF5_USE_FILE_LOCKING=FALSE ${PSHELL:-pshell} sweep '$spec' --merge-only ${OUT:+--out '$OUT'}"
echo "submitted array $array ($tasks tasks x $ntasks ranks) and its merge"
