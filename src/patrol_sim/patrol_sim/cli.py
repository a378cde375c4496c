"""The `patrol` command. Subcommands are plugins in the entry-point group `patrol.commands`, so
the packages that bring torch (`train`, `reproduce`, …) add theirs without the core importing
them. Every expected failure ends with one line and exit status 2, never a traceback."""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import entry_points

COMMAND_GROUP = "patrol.commands"


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="patrol", description="Multi-robot patrolling on graphs.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for ep in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        try:
            register = ep.load()
        except Exception as exc:  # one broken plugin must not take the whole CLI down
            print(f"patrol: warning: command '{ep.name}' failed to load: {exc}", file=sys.stderr)
            continue
        register(sub, ep.name)
    return parser


def user_errors() -> tuple[type[BaseException], ...]:
    from patrol_sim.engine import EngineError
    from patrol_sim.maps import MapError
    from patrol_sim.policy import PolicyError

    return (CLIError, MapError, PolicyError, EngineError, ValueError, OSError)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print("patrol: interrupted", file=sys.stderr)
        return 130
    except user_errors() as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__
        print(f"patrol {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
