#!/usr/bin/env bash
# Run (or resume) sweeps on this machine with one mpiexec each.
#
#   jobs/run_local.sh SPEC.toml [SPEC.toml ...]
#
# NP ranks (default: the number of cores) in groups of RANKS_PER_RUN (default 1):
# NP / RANKS_PER_RUN runs side by side. Every call resumes: points already done
# are kept, missing or failed ones run. Results: a folder beside each spec,
# named after it, holding points/*.nc and the merged sweep.nc.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(dirname "$here")"
pshell="${PSHELL:-$root/.venv/bin/pshell}"
np="${NP:-$(nproc)}"
k="${RANKS_PER_RUN:-1}"
# one BLAS thread per rank: the ranks already fill the cores
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
if [ "$(id -u)" = 0 ]; then
    export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
export OMPI_MCA_rmaps_base_oversubscribe=1
[ $# -ge 1 ] || { echo "usage: $0 SPEC.toml [SPEC.toml ...]" >&2; exit 2; }
status=0
for spec in "$@"; do
    mpiexec -n "$np" "$pshell" sweep "$spec" --ranks-per-run "$k" --resume || status=$?
done
exit $status
