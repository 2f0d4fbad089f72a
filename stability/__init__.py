"""Inertia, SLEPc eigenproblems, critical points and mode analysis on the
problem protocol of :mod:`continuation.protocol`.  Knows nothing of shells."""
