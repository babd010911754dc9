"""The ``swarmnav`` command line.

Each sub-command lives in its own module of :mod:`swarmnav.commands` with two functions:
``add_parser(subparsers)`` declares its arguments and ``run(args) -> int`` does the work. Bad
input raises :class:`swarmnav.errors.InputError` or :class:`~swarmnav.errors.UsageError`; this
module turns those into one line on stderr and exit status 2, without a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from swarmnav import __version__
from swarmnav.errors import EXIT_INPUT, EXIT_SOLVER, InputError, SolverError, UsageError

# sub-command name -> module in swarmnav.commands (in the order ``--help`` lists them)
COMMANDS = {
    "demo": "demo",
    "check": "check",
    "calibrate": "calibrate",
    "import": "import_",
    "simulate": "simulate",
    "plot": "plot",
    "reconstruct": "reconstruct",
    "batch": "batch",
    "evaluate": "evaluate",
    "montecarlo": "montecarlo",
    "export-c": "export_c",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every sub-command, or of ``only`` (a name of :data:`COMMANDS`): a
    command imports its own modules alone (``calibrate`` brings the calibration package and
    scipy.signal, seconds that ``reconstruct`` has no use for)."""
    parser = argparse.ArgumentParser(
        prog="swarmnav",
        description="GPS + a swarm of accelerometers (no gyroscope): simulate, calibrate, "
                    "reconstruct, evaluate.")
    parser.add_argument("--version", action="version", version=f"swarmnav {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module in COMMANDS.items():
        if only is None or name == only:
            importlib.import_module(f"swarmnav.commands.{module}").add_parser(sub)
    return parser


def _command(argv: list[str]) -> str | None:
    """The sub-command ``argv`` names (its first word that is not an option), if it is one."""
    word = next((a for a in argv if not a.startswith("-")), None)
    return word if word in COMMANDS else None


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 1 solver failure, 2 bad input,
    3 written with fallback rows: :mod:`swarmnav.errors`)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command(argv))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(message)s")
    try:
        return int(args.run(args) or 0)
    except (InputError, UsageError) as err:
        print(f"swarmnav {args.command}: error: {err}", file=sys.stderr)
        return EXIT_INPUT
    except SolverError as err:
        print(f"swarmnav {args.command}: solver failure: {err}", file=sys.stderr)
        return EXIT_SOLVER
    except KeyboardInterrupt:
        print(f"swarmnav {args.command}: interrupted", file=sys.stderr)
        return 130
