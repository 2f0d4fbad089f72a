#!/usr/bin/env bash
# The collapse points of the phase diagram run on the 2-core VM, in the order of
# jobs/phase_parts/*.toml (each a product of a few points of jobs/phase.toml, with the
# same keys, so they share its point files), two single-rank points side by side;
# resumable (re-running continues every unfinished point from its checkpoint), then
# the merge of all done points into docs/sweeps/phase/sweep.nc (the 40-point sweep).
# Usage: bash scripts/phase_runs.sh [PART ...]   (default: a b c d e f g h)
set -u
cd "$(dirname "$0")/.."
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
export OMPI_MCA_rmaps_base_oversubscribe=1 OMPI_MCA_btl_vader_single_copy_mechanism=none
export NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.venv/numba-cache}
OUT=docs/sweeps/phase
mkdir -p "$OUT"
for part in "${@:-a b c d e f g h}"; do
  for p in $part; do
    echo "$(date -u +%FT%TZ) part $p" >> "$OUT/RUN.log"
    mpiexec -n 2 .venv/bin/pshell sweep "jobs/phase_parts/$p.toml" --ranks-per-run 1 --resume \
      --out "$OUT" --no-progress >> "$OUT/RUN.log" 2>&1 || echo "part $p failed" >> "$OUT/RUN.log"
  done
done
.venv/bin/pshell sweep jobs/phase.toml --merge-only --out "$OUT" >> "$OUT/RUN.log" 2>&1
