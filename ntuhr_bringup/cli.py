"""The ``ntuhr`` command line: one entry point, one subcommand per capability.

Each package contributes its subcommands through a module with a
``register(subparsers) -> None`` function that adds parsers and sets ``func`` (a callable
taking the parsed ``argparse.Namespace`` and returning an exit code). Modules are imported
lazily so that ``ntuhr plan`` does not pay for pybullet or rclpy.

Exit codes: 0 success, 1 the job ran but failed (no plan found, a node could not be kept
up, a full disk), 2 bad input (a one-line reason on stderr, argument errors included; the
shared argument types are in :mod:`ntuhr_bringup.argtypes`).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# (module, subcommands it registers): the module is imported only when one of them is used
# or when the full help is asked for.
SUBCOMMAND_MODULES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("ntuhr_bringup.bringup_cli", ("bringup",)),
    ("ntuhr_bringup.goal_cli", ("goal",)),
    ("ntuhr_bringup.plot_cli", ("plot",)),
    ("ntuhr_bringup.bag_cli", ("bag",)),
    ("ntuhr_planning.cli", ("plan",)),
    ("ntuhr_vision.cli", ("stereo",)),
    ("ntuhr_faces.cli", ("faces",)),
    ("ntuhr_description.cli", ("describe",)),
    ("ntuhr_description.sim_cli", ("sim",)),
)


class CliError(Exception):
    """Bad input to a subcommand: printed as one line, exit code 2."""


class JobFailed(Exception):
    """The job ran and failed (a full disk, a corrupt file met midway): one line, exit code 1."""


class _Parser(argparse.ArgumentParser):
    """Argument errors as one line naming the subcommand (the usage is one ``--help`` away)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = _Parser(
        prog="ntuhr", description="The NTUHR-II robot stack (ROS 2 Jazzy)."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name, commands in SUBCOMMAND_MODULES:
        if only is not None and only not in commands:
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # a capability not built yet
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    known = {c for _, cmds in SUBCOMMAND_MODULES for c in cmds}
    parser = build_parser(first if first in known else None)
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"ntuhr {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (JobFailed, OSError) as exc:  # OSError: a full disk, a folder that went away
        print(f"ntuhr {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    # run through the canonical module so that CliError raised by subcommands is ours
    from ntuhr_bringup.cli import main as _main

    sys.exit(_main())
