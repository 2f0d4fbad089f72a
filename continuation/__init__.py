"""Pseudo-arc-length continuation on any problem with the protocol of
:mod:`continuation.protocol` (it knows nothing of shells)."""

from .arclength import Continuation
from .branch import Branch, Event, Point
from .options import ContinuationOptions, OptionsError
from .switching import NormalForm, normal_form, switch_branch

__all__ = ["Branch", "Continuation", "ContinuationOptions", "Event", "OptionsError", "Point",
           "NormalForm", "normal_form", "switch_branch"]
