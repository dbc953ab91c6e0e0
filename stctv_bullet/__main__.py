"""``python -m stctv_bullet`` and the ``stctv-bullet`` command."""

import signal
import sys


def main() -> int:
    """The command line, with a Ctrl-C while it loads said in one line.

    Loading the command (numpy, the plants) takes ~0.3 s, before :func:`stctv_bullet.cli.main`
    handles interrupts: a Ctrl-C then printed the import's traceback.
    """
    try:
        from .cli import main as command

        return command()  # which says a later Ctrl-C itself, from its arguments' parse on
    except KeyboardInterrupt:
        print(f"error: interrupted by signal {int(signal.SIGINT)} while starting; no file was "
              "written", file=sys.stderr)
        return 128 + int(signal.SIGINT)


if __name__ == "__main__":
    sys.exit(main())
