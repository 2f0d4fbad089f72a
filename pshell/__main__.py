"""``python -m pshell`` is the ``pshell`` command."""

from .cli import entry

entry()
