"""The ``pshell`` console script: thread defaults, then :func:`pshell.cli.main`.

pshell's parallelism is its MPI ranks (and sweep lanes).  OpenBLAS (Debian's
``openblas-pthread``, under MUMPS) would start a thread per core in every rank as
well, and ranks and threads then compete for the same cores: with two busy
processes on the 2-core VM one level-5 factorisation took 2.04-2.20 s with
OpenBLAS's threads and 1.33-1.74 s with one (``benchmarks/_floor.py --level 5``,
measured twice each, 2026-12-15).  So the command sets ``OPENBLAS_NUM_THREADS``
and ``OMP_NUM_THREADS`` to 1 unless they are set.  This must happen before
numpy or PETSc are loaded, which is why the console script starts here and
not in :mod:`pshell.cli` (which imports numpy).
"""

from __future__ import annotations

import os

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


def entry() -> None:
    """Console-script entry point."""
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    from pshell.cli import main

    raise SystemExit(main())
