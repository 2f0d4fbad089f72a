# Thin wrappers; everything they run is visible here or in scripts/.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
PSHELL := $(VENV)/bin/pshell
# Open MPI refuses root without these; oversubscribe lets tests use more
# ranks than cores.
ifeq ($(shell id -u),0)
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
endif
export OMPI_MCA_rmaps_base_oversubscribe := 1
export OMPI_MCA_btl_vader_single_copy_mechanism := none
MPIEXEC := mpiexec -n 2
NUMBA_CACHE_DIR ?= $(CURDIR)/.venv/numba-cache
export NUMBA_CACHE_DIR

.PHONY: setup demo test test-serial test-mpi bench lint clean

setup: $(VENV)/.setup-done

$(VENV)/.setup-done: scripts/setup.sh pyproject.toml
	bash scripts/setup.sh
	touch $@

demo: setup
	$(MPIEXEC) $(PSHELL) demo --out demo-out

test: setup
	$(PY) -m pytest -q tests
	timeout 1500 $(MPIEXEC) $(PY) -m pytest -q -m mpi tests

test-serial: setup
	$(PY) -m pytest -q tests

test-mpi: setup
	timeout 1500 $(MPIEXEC) $(PY) -m pytest -q -m mpi tests

bench: setup
	$(PY) benchmarks/assembly.py
	$(MPIEXEC) $(PY) benchmarks/assembly.py
	$(MPIEXEC) $(PY) benchmarks/continuation.py --levels 5
	$(PY) benchmarks/sweep.py

lint: setup
	$(PY) -m ruff --version >/dev/null 2>&1 || PIP_CONSTRAINT=$(VENV)/constraints.txt $(PY) -m pip install -q ruff
	$(PY) -m ruff check .

clean:
	rm -rf $(VENV) demo-out
