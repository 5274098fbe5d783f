"""
The ``cell-injection`` command.

Each subcommand lives beside the code it drives and registers itself through ``add_parser``:
``predict`` and ``curve`` in :mod:`cell_injection.mechanics.cli`, ``demo`` in
:mod:`cell_injection.demo`, ``analyze`` in :mod:`cell_injection.analysis.cli`, ``campaign`` in
:mod:`cell_injection.supervision.cli`, ``log`` in :mod:`cell_injection.recording.cli`, ``plan`` in
:mod:`cell_injection.motion.cli`, ``design`` in :mod:`cell_injection.analysis.design_cli`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from . import __version__
from .errors import ParameterError

#: every subcommand: its name, the module that registers and runs it (``add_parser``), and its
#: one-line help.  A module is imported only when one of its subcommands runs (a module's
#: imports cost up to seconds: scipy.stats, matplotlib, rclpy); ``cell-injection --help`` lists
#: the subcommands from this table and imports none of them.
SUBCOMMANDS = (
    ("predict", "cell_injection.mechanics.cli", "one equilibrium state as JSON or text"),
    ("curve", "cell_injection.mechanics.cli",
     "force-deformation table (CSV) and the paper's Fig. 5/6 panels"),
    ("demo", "cell_injection.demo", "run the four nodes and one simulated injection"),
    ("analyze", "cell_injection.analysis.cli",
     "analyse injection logs: C1 per run, k and g of Eq. (27)"),
    ("campaign", "cell_injection.supervision.cli",
     "simulate an identification campaign (one log per run)"),
    ("log", "cell_injection.recording.cli",
     "work on the logs (rosbag2 bags) the supervisor writes"),
    ("plan", "cell_injection.motion.cli", "plan the injection that deforms the cell least"),
    ("design", "cell_injection.analysis.design_cli",
     "recommend velocities and accelerations that determine k0..k2 and g0..g2 to a given "
     "precision"),
)


def _register(sub, module_name) -> bool:
    """The module's own parsers (False when the module is not installed)."""
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name != module_name:  # a real missing dependency, not a missing subcommand module
            raise
        return False
    module.add_parser(sub)
    return True


def _command_of(argv) -> str | None:
    """The subcommand argv names: its first word that is not an option (None if none)."""
    for word in argv:
        if word == "--":
            return None
        if not word.startswith("-"):
            return word
    return None


def build_parser(argv=None) -> argparse.ArgumentParser:
    """
    The command's parser.  Without ``argv`` every subcommand's parser is built (every module
    imported); with it only the named subcommand's module is, the others are listed by name and
    help.
    """
    parser = argparse.ArgumentParser(
        prog="cell-injection", description="Membrane-theory model of robotic cell microinjection."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    if argv is None:
        modules = {module for _, module, _ in SUBCOMMANDS}
    else:
        wanted = _command_of(argv)
        modules = {module for name, module, _ in SUBCOMMANDS if name == wanted}
    done = set()
    for name, module, help_text in SUBCOMMANDS:
        if module not in modules:
            sub.add_parser(name, help=help_text)     # listed; its options parse when it runs
        elif module not in done:
            done.add(module)
            _register(sub, module)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        code = int(args.run(args) or 0)
        sys.stdout.flush()            # a closed pipe shows here, not at interpreter exit
        return code
    except BrokenPipeError:
        # the reader of stdout went away (``| head``): stop quietly, as Unix tools do
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141                    # 128 + SIGPIPE, what a shell reports for such a tool
    except ParameterError as exc:
        print(f"cell-injection {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cell-injection {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
