"""``python -m skyherd.runtime ROLE ...``: the same ``skyherd aerial|robot|world`` commands, without
loading the rest of the command line (the launcher starts its processes this way)."""

from skyherd.cli import (
    cli,
    processes,  # noqa: F401  (registers the commands)
)

if __name__ == "__main__":
    cli()
