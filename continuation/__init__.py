"""Pseudo-arc-length continuation on any problem with the small protocol of
:mod:`continuation.protocol`.  Knows nothing of shells."""
