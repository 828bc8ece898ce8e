"""``python -m rpgc ARGS``: rpgc's command line, run by this package (the study runner
launches each run this way)."""

import signal
import sys

from . import _native


def main() -> None:
    """Run the command line on ``sys.argv`` and exit with its status."""
    # The command line stops on Ctrl-C as the `rpgc` binary does, not at Python's next check.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    sys.exit(_native.cli_main(["rpgc", *sys.argv[1:]]))


if __name__ == "__main__":
    main()
