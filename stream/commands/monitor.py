"""Watching a live stream (`gesturecast monitor`): rate, delay, gaps, datagram sizes, and a PNG plot."""

from __future__ import annotations

import argparse

from gesturecast.stream.wire.addresses import DEFAULT_HOST, OSC_PORT, VMC_PORT, WS_PORT


def run(args: argparse.Namespace) -> int:
    """Run the command; returns 0 when frames arrived, 1 when none did (a plot that cannot be written raises)."""
    import sys

    from gesturecast.model.core.errors import GesturecastError
    from gesturecast.stream.commands._signals import stop_on_signals
    from gesturecast.stream.tools.monitor import Monitor, MonitorOptions

    transport, address = next(
        (name, getattr(args, name)) for name in ("osc", "vmc", "ws") if getattr(args, name) is not None
    )
    joints = tuple(name for name in args.joints.split(",") if name.strip())
    options = MonitorOptions(
        transport=transport,
        address=address,
        duration=args.duration,
        idle=args.idle,
        plot=args.plot,
        joints=joints,
        fps=args.fps,
    )
    monitor = Monitor(options)
    stop = stop_on_signals()
    print(f"monitor: {monitor.assembler.transport} on {monitor.receiver.address} (Ctrl-C to stop)", flush=True)
    summary = monitor.run(sys.stdout, stop)
    print(summary.text(), flush=True)
    if summary.plot_error:
        raise GesturecastError(summary.plot_error)
    return 0 if summary.frames else 1


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser(
        "monitor",
        help="receive a live stream and report frame rate, delay, gaps and sizes",
        description=f"Listens for raw OSC or VMC datagrams (binds {DEFAULT_HOST} unless HOST is given; a bare --osc is "
        f"port {OSC_PORT}, --vmc {VMC_PORT}) or connects to a WebSocket stream (default "
        f"ws://{DEFAULT_HOST}:{WS_PORT}/, "
        "retrying until it is up). Prints a line a second and a summary on exit. 'delay' is how much "
        "later than the least-delayed frame each frame arrived, from the stream time every frame "
        "carries; 'jitter' is the mean change of that delay between consecutive frames.",
    )
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--osc", nargs="?", const="", metavar="[HOST:]PORT", help="receive raw OSC (/gesturecast/...)")
    source.add_argument("--vmc", nargs="?", const="", metavar="[HOST:]PORT", help="receive the VMC protocol")
    source.add_argument("--ws", nargs="?", const="", metavar="URL", help="connect to a WebSocket stream")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--idle", type=float, help="stop when nothing has arrived for this many seconds")
    p.add_argument(
        "--plot",
        metavar="OUT.png",
        help="on exit, plot the joints' world positions over time as a PNG (the most recent 10 minutes)",
    )
    p.add_argument(
        "--joints",
        default="Head,LeftHand,RightHand",
        help="comma-separated joint names to plot (VMC: HumanBodyBones names); default %(default)s",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=30.0,
        help="VMC: frame rate that turns /VMC/Ext/T into frame indices (default %(default)s)",
    )
    p.set_defaults(handler=run)
