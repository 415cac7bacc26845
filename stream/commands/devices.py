"""Audio input devices (`gesturecast devices`)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.stream.live.devices import format_devices

    text, ok = format_devices()
    print(text)
    return 0 if ok else 1


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser("devices", help="list audio input devices (exit code 1 when there are none)")
    p.set_defaults(handler=run)
