"""pshell: buckling and collapse of thin elastic (orthotropic) shells.

Kirchhoff-Love shells on Loop subdivision surfaces, distributed with
PETSc DMPlex.  Importing pshell has no side effects: PETSc is initialised by
the entry points (the ``pshell`` command, the test suite, the benchmarks).
"""

__version__ = "0.1.0"
