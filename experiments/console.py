"""The ``meshmark`` console script: :func:`experiments.cli.main`, imported here, so that a Ctrl-C at
any moment, even while the command line is still being imported or its arguments parsed, ends in
one line and exit code 130, never a traceback.  (A spawned worker re-imports the script's module:
this one costs it nothing.)"""

from __future__ import annotations

import sys


def main() -> int:
    try:
        from experiments.cli import main as run_command

        return run_command()
    except KeyboardInterrupt:
        print("meshmark: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
