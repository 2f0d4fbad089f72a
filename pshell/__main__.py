"""``python -m pshell`` is the ``pshell`` command."""

from pshell.launch import entry

entry()
