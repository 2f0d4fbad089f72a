"""Test set-up: PETSc is initialised here (the test suite is an entry point).

Run serially with ``pytest tests`` and collectively with
``mpiexec -n 2 python -m pytest -m mpi tests``; under MPI only rank 0 reports.
"""

import os
import sys

import petsc4py

petsc4py.init(sys.argv[:1])

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from mpi4py import MPI  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def pytest_configure(config):
    if MPI.COMM_WORLD.size > 1 and MPI.COMM_WORLD.rank > 0:
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - one reporter only


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def comm():
    from petsc4py import PETSc

    return PETSc.COMM_WORLD
