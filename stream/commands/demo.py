"""The out-of-the-box demo (`gesturecast demo`): the shipped model and speech, streamed in real time on a
loop to the browser viewer, raw OSC and VMC on localhost."""

from __future__ import annotations

import argparse
import time
import webbrowser

from gesturecast.stream.wire.addresses import DEFAULT_HOST, OSC_PORT, VMC_PORT, WS_PORT

LAUNCHED = time.monotonic()


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    from gesturecast.model.inference.pretrained import asset_path
    from gesturecast.stream.commands._signals import stop_on_signals
    from gesturecast.stream.live.session import SessionOptions, build_engine

    options = SessionOptions(
        model=args.model,
        style=args.style,
        mic=args.mic,
        device=args.device,
        wav=None if args.mic else str(asset_path("demo_speech.wav")),
        loop=True,
        osc=args.osc,
        vmc=args.vmc,
        ws=args.ws,
    )
    engine, endpoints = build_engine(options)
    stop = stop_on_signals()
    for line in endpoints.lines():
        print(line, flush=True)
    print(f"style {engine.frame.style or options.style or 'default'}; Ctrl-C stops", flush=True)
    if args.open and endpoints.viewer_url:
        webbrowser.open(endpoints.viewer_url)
    summary = engine.run(duration=args.duration, stop=stop)
    print(summary.text(), flush=True)
    if summary.frames:
        print(f"first pose {summary.first_frame_at - LAUNCHED:.2f} s after launch", flush=True)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser("demo", help="stream the shipped speech (or your microphone) through the default model")
    p.add_argument("--model", default="default", help=argparse.SUPPRESS)
    p.add_argument("--style", help="a named style of the model (see `gesturecast styles`)")
    p.add_argument("--mic", action="store_true", help="use the microphone instead of the bundled speech")
    p.add_argument("--device", help="microphone: device index or name substring")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--open", action="store_true", help="open the viewer in a browser")
    p.add_argument(
        "--ws", default="", metavar="HOST:PORT", help=f"viewer and WebSocket address (default {DEFAULT_HOST}:{WS_PORT})"
    )
    p.add_argument(
        "--osc", default="", metavar="HOST:PORT", help=f"raw OSC destination (default {DEFAULT_HOST}:{OSC_PORT})"
    )
    p.add_argument(
        "--vmc", default="", metavar="HOST:PORT", help=f"VMC destination (default {DEFAULT_HOST}:{VMC_PORT})"
    )
    p.set_defaults(handler=run)
