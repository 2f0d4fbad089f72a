#!/usr/bin/env bash
# Install what pshell needs: Debian's PETSc/SLEPc stack (as root, when
# missing), then a virtual environment that sees the system packages and holds
# pshell in editable mode.  Idempotent; run by `make setup` (and so by `make
# demo` and `make test`).
set -euo pipefail
cd "$(dirname "$0")/.."
# any failing step stops the set-up with the step that failed
trap 'echo "setup: failed (exit $?) at line $LINENO: $BASH_COMMAND" >&2' ERR

DEBS="python3-petsc4py python3-slepc4py python3-mpi4py python3-numpy python3-scipy
python3-netcdf4 python3-xarray python3-gmsh python3-matplotlib python3-numba
python3-venv python3-pip python3-setuptools python3-pytest python3-tqdm
python3-nbclient python3-nbformat python3-ipykernel
libpetsc-real3.18-dev libslepc-real3.18-dev openmpi-bin"
# python3-nbclient/-nbformat/-ipykernel: tests/test_notebook.py executes
# examples/analysis.ipynb (its kernel is the venv's python, which sees them).
PY=/usr/bin/python3

missing=""
for p in $DEBS; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
        echo "setup: installing Debian packages:$missing"
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq
        apt-get install -y -qq --no-install-recommends $missing >/dev/null
    else
        echo "setup: missing system packages:$missing" >&2
        echo "setup: install them (e.g. sudo apt-get install$missing) or see README 'Other systems'" >&2
        exit 1
    fi
fi

$PY - <<'PYEOF'
import petsc4py, slepc4py, mpi4py, numpy, scipy, numba, netCDF4, xarray, gmsh, matplotlib
from petsc4py import PETSc
v = PETSc.Sys.getVersion()
assert v[:2] == (3, 18) or v[0] == 3 and v[1] >= 18, f"PETSc {v} unsupported"
PYEOF

if [ ! -x .venv/bin/python ]; then
    $PY -m venv --system-site-packages .venv
fi
# pip must never replace the compiled stack petsc4py/numba were built against.
.venv/bin/python - > .venv/constraints.txt <<'PYEOF'
import importlib.metadata as md
for name in ("numpy", "scipy", "numba", "llvmlite", "mpi4py", "petsc4py", "slepc4py",
             "netCDF4", "xarray", "matplotlib", "pytest"):
    try:
        print(f"{name}=={md.version(name)}")
    except md.PackageNotFoundError:
        pass
PYEOF
export PIP_CONSTRAINT="$PWD/.venv/constraints.txt"
if ! log=$(.venv/bin/python -m pip install -q --no-build-isolation --no-deps -e . 2>&1); then
    echo "$log" >&2
    echo "setup: installing pshell into .venv failed (pip install -e .; output above)" >&2
    exit 1
fi
.venv/bin/python -c "import pshell, continuation, stability, tqdm, nbclient" 
echo "setup: ok ($(.venv/bin/python -c 'from petsc4py import PETSc; print("PETSc %d.%d.%d" % PETSc.Sys.getVersion())'))"
