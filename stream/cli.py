"""The `gesturecast` command line: one subcommand per job, each a thin wrapper over library code.

Expected mistakes (`GesturecastError`) are printed as one line on stderr with exit code 2; heavy
modules are imported inside the handlers so `gesturecast --help` stays fast and never needs PortAudio.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from importlib import import_module
from importlib.metadata import version

from gesturecast.model.core.errors import GesturecastError
from gesturecast.stream.commands._signals import ignore_signals

Handler = Callable[[argparse.Namespace], int]

#: Subcommand modules in gesturecast.stream.commands, each with `register(sub)`, in --help order.
COMMANDS = (
    "demo",
    "stream",
    "styles",
    "devices",
    "generate",
    "prepare",
    "train",
    "synth",
    "evaluate",
    "model_info",
    "monitor",
    "bench",
    "export_onnx",
)


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="gesturecast", description="Speech in, full-body co-speech gestures out, live."
    )
    parser.add_argument("--version", action="version", version=f"gesturecast {version('gesturecast')}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        import_module(f"gesturecast.stream.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    try:
        return handler(args)
    except GesturecastError as exc:
        print(f"gesturecast {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the machine rather than the input: a full disk, a vanished folder, no permission
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"gesturecast {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def run_and_exit() -> None:
    """The console script: `main`, then SIGINT and SIGTERM ignored while the interpreter shuts down (a late
    Ctrl-C must not kill a process whose work is done: Python resets its own handlers at exit; `main` itself
    leaves no signal ignored, since in-process callers' later child processes would inherit that)."""
    code = main()
    ignore_signals()
    sys.exit(code)


if __name__ == "__main__":
    run_and_exit()
