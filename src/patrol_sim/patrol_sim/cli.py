"""The `patrol` command. Subcommands are plugins in the entry-point group `patrol.commands`, so
the packages that bring torch (`train`, `reproduce`, …) add theirs without the core importing
them. Every expected failure ends with one line and exit status 2, never a traceback."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from importlib.metadata import entry_points

COMMAND_GROUP = "patrol.commands"


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


def first_line(exc: BaseException, limit: int = 120) -> str:
    """An exception's first line for a one-line message: at most `limit` characters, cut at a
    word with "…" (a library's first line can be a paragraph); its class name if it has none."""
    text = (str(exc).strip().splitlines() or [exc.__class__.__name__])[0]
    if len(text) <= limit:
        return text
    return text[:limit].rsplit(" ", 1)[0].rstrip(" ,.;:") + "…"


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(argv=None) -> argparse.ArgumentParser:
    """All commands; or, given the command line, only the command it runs, so that a plugin's
    heavy imports (torch) do not slow down every other command."""
    parser = Parser(prog="patrol", description="Multi-robot patrolling on graphs.")
    # required: with no command, one line of error as for any other, not the whole help
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser,
                                required=True)
    eps = sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name)
    first = next((a for a in argv or () if not a.startswith("-")), None)
    if first in {ep.name for ep in eps}:
        eps = [ep for ep in eps if ep.name == first]
    for ep in eps:
        try:
            register = ep.load()
        except Exception as exc:  # one broken plugin must not take the whole CLI down
            print(f"patrol: warning: command '{ep.name}' failed to load: {exc}", file=sys.stderr)
            continue
        register(sub, ep.name)
    return parser


def user_errors() -> tuple[type[BaseException], ...]:
    from patrol_sim.engine import EngineError
    from patrol_sim.evaluation import EvaluationError
    from patrol_sim.maps import MapError
    from patrol_sim.policy import PolicyError

    return (CLIError, MapError, PolicyError, EngineError, EvaluationError, ValueError, OSError)


class _StdoutOutlivingItsReader:
    """stdout for a command whose reader may leave early (`patrol eval … | head`): once the pipe
    is closed the rest of the printout is dropped and the command goes on, so the result files
    it writes after its tables are still written."""

    def __init__(self, stream):
        self._stream = stream
        self._closed = False

    def write(self, text):
        if not self._closed:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._reader_left()
        return len(text)

    def flush(self):
        if not self._closed:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._reader_left()

    def _reader_left(self):
        self._closed = True
        try:  # what is still buffered, and Python's flush at exit, go nowhere instead
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError):  # a stream without a file descriptor (a test's capture)
            pass

    def __getattr__(self, name):
        return getattr(self._stream, name)


def command_prog(args) -> str:
    """The name of the command parsed into `args`, as its errors start: a nested command
    (`patrol map generate`) sets its own prog."""
    return getattr(args, "prog", None) or f"patrol {args.command}"


_interrupted = False  # a Ctrl-C arrived since run_reporting began


def _on_sigint(signum, frame):
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a Ctrl-C arrived that was not acted on. Python drops a
    KeyboardInterrupt that lands in a weakref callback or a __del__ ("Exception ignored in ..."),
    which an import or a garbage collection can run at any moment, so a long loop (a training's
    updates) calls this at its safe points and does not run on past a Ctrl-C."""
    if _interrupted:
        raise KeyboardInterrupt


def run_reporting(call, prog: str, interrupted_by: str | None = None) -> int:
    """Run a command's `call()` -> its exit status (None counts as 0): an expected failure
    (`user_errors`) becomes one line `PROG: error: ...` and status 2, Ctrl-C one line
    `PROG: interrupted` (`interrupted_by` instead of PROG when given) and status 130, never a
    traceback. `patrol` and the experiments/ and benchmarks/ scripts end this way. Ctrl-C is
    also remembered for `raise_if_interrupted` (where SIGINT has Python's default handler: one
    that is ignored, as in a background job, stays so)."""
    global _interrupted
    _interrupted = False
    remember = (threading.current_thread() is threading.main_thread()  # signal.signal's rule
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler)
    if remember:
        signal.signal(signal.SIGINT, _on_sigint)
    try:
        return int(call() or 0)
    except KeyboardInterrupt:
        print(f"{interrupted_by or prog}: interrupted", file=sys.stderr)
        return 130
    except user_errors() as exc:
        msg = first_line(exc, limit=1000)  # the project's own messages are whole lines
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return 2
    finally:
        if remember:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # said by the command given, as its other errors are (argparse: by `patrol`)
        parser.exit(2, f"{command_prog(args)}: error: unrecognized arguments: {' '.join(unknown)}\n")
    args.argv = argv  # the command as given, for the files that record it
    stdout = sys.stdout
    sys.stdout = _StdoutOutlivingItsReader(stdout)
    try:
        # a nested command (`patrol map generate`) sets its own prog, as argparse's errors say it
        return run_reporting(lambda: args.run(args), command_prog(args), interrupted_by="patrol")
    finally:
        sys.stdout.flush()  # here, where a reader that left is caught, not at the exit
        sys.stdout = stdout


if __name__ == "__main__":  # pragma: no cover
    # `python -m patrol_sim.cli`: run the installed module, not this __main__ copy, so that the
    # error classes raised by the commands are the ones caught above.
    from patrol_sim.cli import main as installed_main

    sys.exit(installed_main())
