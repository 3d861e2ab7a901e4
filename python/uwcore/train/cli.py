"""The command registry of ``python -m uwcore.train``.

A training command is a module ``uwcore/train/<name>.py`` that defines ``COMMAND = Command(...)``;
``python -m uwcore.train`` imports every module of the package that is not one of the shared
utilities and lists those that define one. So adding a command is adding one file, and a command
that is not implemented does not appear.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

#: Modules of this package that are shared utilities, not commands.
UTILITY_MODULES = frozenset(
    {"checkpoint", "cli", "config", "export", "images", "log", "model_card", "progress", "seeds"}
)


@dataclass(frozen=True)
class Command:
    """One training command: its name (``stereo``, ``segment``, ``restore``), a one-line help,
    a function adding its flags to a parser, and the function that runs it with the parsed
    arguments (returns the process exit code)."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def discover() -> dict[str, Command]:
    """Every ``COMMAND`` defined by a module of this package, by name."""
    import uwcore.train as pkg

    found: dict[str, Command] = {}
    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name.startswith("_") or info.name in UTILITY_MODULES:
            continue
        mod = importlib.import_module(f"uwcore.train.{info.name}")
        cmd = getattr(mod, "COMMAND", None)
        if isinstance(cmd, Command):
            if cmd.name in found:
                raise RuntimeError(f"two training modules define the command {cmd.name!r}")
            found[cmd.name] = cmd
    return found


def main(argv: Sequence[str] | None = None, commands: dict[str, Command] | None = None) -> int:
    """Parses ``argv`` and runs the chosen command; returns the exit code."""
    cmds = discover() if commands is None else commands
    ap = argparse.ArgumentParser(
        prog="python -m uwcore.train",
        description="Train uw's networks on simulator renders (training seeds 1000000+, "
        "validation 2000000+; evaluation seeds 10000+ are never used for training).",
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    for name in sorted(cmds):
        p = sub.add_parser(name, help=cmds[name].help, description=cmds[name].help)
        cmds[name].add_arguments(p)
    args = ap.parse_args(argv)
    if args.command is None:
        ap.print_help(sys.stderr)
        if not cmds:
            print("\nno training command is implemented yet", file=sys.stderr)
        return 2
    return cmds[args.command].run(args)
