#!/usr/bin/env bash
# The collapse runs quoted in the README, one after the other, each resumable:
# re-running this script continues every unfinished run from its checkpoint.
# Usage: [RANKS=n] bash scripts/collapse_runs.sh [RUN ...]   (default: all, in this order;
# RANKS MPI ranks per run, default 2; at level 4 one rank factorises as fast as two,
# so two lanes of single-rank runs side by side do twice the work on this machine).
# A checkpoint resumes only on the rank count that wrote it.
set -u
cd "$(dirname "$0")/.."
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
export OMPI_MCA_rmaps_base_oversubscribe=1 OMPI_MCA_btl_vader_single_copy_mechanism=none
export NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.venv/numba-cache}
declare -A SET=(
  [rh50_level4]="--set mesh.level=4"
  [rh30_level4]="--set mesh.level=4 --set shell.slenderness=30"
  [rh50_level5]="--set mesh.level=5"
  [rh110_level5]="--set mesh.level=5 --set shell.slenderness=110"
  [rh110_level4]="--set mesh.level=4 --set shell.slenderness=110"
  [rh90_lam0.25_level4]="--set mesh.level=4 --set shell.slenderness=90 --set shell.lam=0.25"
  [rh90_lam4_level4]="--set mesh.level=4 --set shell.slenderness=90 --set shell.lam=4"
  [rh70_level4]="--set mesh.level=4 --set shell.slenderness=70"
  [rh30_lam0.1_level4]="--set mesh.level=4 --set shell.slenderness=30 --set shell.lam=0.1"
  [rh30_lam4_level4]="--set mesh.level=4 --set shell.slenderness=30 --set shell.lam=4"
  [rh70_lam0.1_level4]="--set mesh.level=4 --set shell.slenderness=70 --set shell.lam=0.1"
  [rh70_lam4_level4]="--set mesh.level=4 --set shell.slenderness=70 --set shell.lam=4"
  [rh110_lam0.1_level4]="--set mesh.level=4 --set shell.slenderness=110 --set shell.lam=0.1"
  [rh110_lam4_level4]="--set mesh.level=4 --set shell.slenderness=110 --set shell.lam=4"
  [rh30_lam0.1_level5]="--set mesh.level=5 --set shell.slenderness=30 --set shell.lam=0.1"
  [rh30_lam0.1_cap10_level4]="--set mesh.level=4 --set shell.slenderness=30 --set shell.lam=0.1 --set shell.polar_cap=10"
  [rh30_lam0.1_cap10_level5]="--set mesh.level=5 --set shell.slenderness=30 --set shell.lam=0.1 --set shell.polar_cap=10"
  [rh30_lam0.1_cap10_J0.8_level4]="--set mesh.level=4 --set shell.slenderness=30 --set shell.lam=0.1 --set shell.polar_cap=10 --set shell.area_barrier=0.8"
  [rh30_lam0.1_cap10_J0.8_level5]="--set mesh.level=5 --set shell.slenderness=30 --set shell.lam=0.1 --set shell.polar_cap=10 --set shell.area_barrier=0.8"
)
ORDER=(rh50_level4 rh30_level4 rh110_level4 rh90_lam0.25_level4 rh90_lam4_level4 rh70_level4
       rh30_lam0.1_level4 rh30_lam4_level4 rh70_lam0.1_level4 rh70_lam4_level4
       rh110_lam0.1_level4 rh110_lam4_level4 rh50_level5 rh110_level5 rh30_lam0.1_level5
       rh30_lam0.1_cap10_level4 rh30_lam0.1_cap10_level5 rh30_lam0.1_cap10_J0.8_level4
       rh30_lam0.1_cap10_J0.8_level5)
for run in "${@:-${ORDER[@]}}"; do
  out=docs/collapse/$run.nc
  [ -f "$out" ] && continue
  resume=""; [ -f "docs/collapse/$run.ckpt.npz" ] && resume="--resume"
  # shellcheck disable=SC2086
  mpiexec -n "${RANKS:-2}" .venv/bin/pshell -v run examples/collapse.toml -o "$out" ${SET[$run]} $resume \
    --no-progress > "docs/collapse/$run.log" 2>&1 || echo "$run failed (see its log)"
done
