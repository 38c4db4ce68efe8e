"""``python -m skyherd`` is the ``skyherd`` command."""

from skyherd.cli import main

main()
