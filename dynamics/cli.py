"""Command-line entry point with pluggable subcommands.

Any module ``cli_<name>.py`` in ``dynamics/`` or one of its subpackages (``eom/``,
``identification/``) that defines ``add_parser(subparsers)`` is picked up
automatically: ``add_parser`` adds its subcommand(s) with ``subparsers.add_parser(...)`` and
sets ``func=<handler>`` via ``set_defaults``; the handler takes the parsed ``argparse.Namespace``
and returns an exit code (``int``). So a new subcommand needs no edit to this file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from pathlib import Path

import dynamics


def subcommand_modules() -> list[str]:
    """Names of the ``cli_*`` modules of ``dynamics`` and its subpackages, sorted (deterministic ``--help``)."""
    found = []
    for prefix, path in [("dynamics", dynamics.__path__)] + [
        (f"dynamics.{p.name}", [str(Path(dynamics.__path__[0]) / p.name)])
        for p in pkgutil.iter_modules(dynamics.__path__) if p.ispkg
    ]:
        found += [f"{prefix}.{m.name}" for m in pkgutil.iter_modules(path) if m.name.startswith("cli_")]
    return sorted(found, key=lambda name: name.rsplit(".", 1)[1])


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m dynamics",
        description="Symbolic Lagrangian EOM of serial hinge chains, checked against MuJoCo.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in subcommand_modules():
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from outputs import OutputPathError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    # Expected user errors: one clear line, no traceback. OutputPathError covers an output that
    # could not be written after the work (OutputWriteError: a full disk, a folder gone).
    except (dynamics.EOMError, OutputPathError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
