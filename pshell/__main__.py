"""``python -m pshell`` is the ``pshell`` command."""

from pshell.cli import entry

entry()
