"""The ``avis`` command: one module per subcommand, thin over the Python API.

Each command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; :data:`COMMANDS` lists them in the order ``avis --help`` shows.
Heavy imports happen inside ``run`` so that ``avis --help`` stays fast.

Exit codes, mapped here and nowhere else:

* 0 success;
* 1 a run or check that did not complete or failed (:class:`avis.errors.RunError`, or a
  command's own "failed" verdict);
* 2 bad input (:class:`avis.errors.InputError`, an unreadable or unwritable file): the
  message names the file, field or variable;
* 130 interrupted (Ctrl-C): what was computed before is kept where the command says;
* 3 an internal error, a bug in avis: the traceback is printed.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
from typing import Sequence

__all__ = ["main", "build_parser", "COMMANDS", "EXIT_OK", "EXIT_FAILED", "EXIT_INPUT",
           "EXIT_INTERRUPTED", "EXIT_BUG"]

EXIT_OK, EXIT_FAILED, EXIT_INPUT, EXIT_BUG, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

#: command modules of this package, in help order
COMMANDS = ("build", "modes", "frf", "table", "effects", "state_space", "build_controller",
            "check_controller", "cosim", "plot", "export", "measure", "identify", "compare",
            "diagnose", "sweep", "main_job")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="avis", description="Active vibration isolation tables: model, FMUs, "
                                 "co-simulation, identification and diagnosis.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"{__name__}.{name}")
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(func=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``avis`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    from avis.errors import InputError, RunError, RunInterrupted

    args = build_parser().parse_args(argv)
    prefix = f"avis {args.command}"
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"{prefix}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except RunInterrupted as exc:
        print(f"{prefix}: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except InputError as exc:
        print(f"{prefix}: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except RunError as exc:
        print(f"{prefix}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:  # a file the user named: missing, unreadable, unwritable
        print(f"{prefix}: {_os_error_text(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except Exception:  # noqa: BLE001 - anything else is a bug in avis
        print(f"{prefix}: internal error (a bug in avis, please report it with this "
              "traceback):", file=sys.stderr)
        traceback.print_exc()
        return EXIT_BUG


def _os_error_text(exc: OSError) -> str:
    what = exc.strerror or str(exc)
    if exc.filename is not None:
        return f"{exc.filename}: {what}"
    return what
