"""The ``twistcap`` command: subcommands that build a configuration or parse a few options and
call the library (one module per group)."""

from __future__ import annotations

import argparse
import sys

from twistcap import __version__
from twistcap.cli.calibration import add_calibration_commands
from twistcap.cli.config import add_config_commands
from twistcap.cli.experiment import add_experiment_commands
from twistcap.cli.model import add_model_commands
from twistcap.cli.people import add_people_command
from twistcap.cli.run import add_run_commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="twistcap",
        description="Markerless multi-camera motion capture with ball joints in exponential "
        "coordinates. Each subcommand has its own --help.",
    )
    parser.add_argument("--version", action="version", version=f"twistcap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    add_model_commands(sub)
    add_run_commands(sub)
    add_people_command(sub)
    add_config_commands(sub)
    add_calibration_commands(sub)
    add_experiment_commands(sub)
    return parser


def _stdout_closed() -> bool:
    """Whether standard output is a pipe whose reader has gone."""
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        return True
    except (OSError, ValueError):
        return False
    try:
        import select

        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poller.poll(0))
    except (OSError, ValueError, AttributeError):  # no poll (Windows) or no descriptor
        return False


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("interrupted: what was done is kept; rerun with --resume to continue",
              file=sys.stderr)  # fmt: skip
        return 130
    except (ValueError, KeyError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError as e:
        if not _stdout_closed():
            print(f"error: {e.strerror or e}", file=sys.stderr)  # another pipe: a real error
            return 2
        # e.g. `twistcap model info | head`: the reader left, which is not an error
        import os

        try:  # what is still buffered goes nowhere, rather than a second error at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):  # stdout without a file descriptor
            pass
        return 141  # as a shell reports a command ended by SIGPIPE
    except OSError as e:  # a folder where a file should be, no permission, disk full, ...
        where = f": {e.filename}" if e.filename else ""
        print(f"error: {e.strerror or e}{where}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
