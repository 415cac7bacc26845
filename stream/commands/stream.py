"""Live streaming (`gesturecast stream`)."""

from __future__ import annotations

import argparse

TOKEN_VARIABLE = "GESTURECAST_TOKEN"


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    if args.avatars is not None:
        from gesturecast.stream.live.avatars import run_from_args

        return run_from_args(args)
    import os
    import signal
    import threading

    from gesturecast.stream.live.session import SessionOptions, build_engine

    options = SessionOptions(model=args.model, style=args.style, wav=args.wav, mic=args.mic, device=args.device,
                             fast=args.fast, loop=args.loop, osc=args.osc, vmc=args.vmc, ws=args.ws,
                             record=args.record, root=args.root, seed=args.seed, temperature=args.temperature,
                             skeleton_map=args.skeleton_map,
                             vmc_root=not args.no_vmc_root, backend=args.backend, precision=args.precision,
                             token=args.token or os.environ.get(TOKEN_VARIABLE))
    engine, lines = build_engine(options)
    stop = threading.Event()
    # Python-level handlers, also after the run (a second Ctrl-C while the summary prints changes nothing):
    # never SIG_IGN, which would outlive this call in-process and be inherited by every process started
    # afterwards (a multiprocessing Pool could then never terminate its workers).
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    for line in lines:
        print(line, flush=True)
    summary = engine.run(duration=args.duration, stop=stop)
    print(summary.text(), flush=True)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser("stream", help="stream poses live from a microphone or a WAV replay",
                       description="A bare --osc, --vmc or --ws uses 127.0.0.1 and the default port "
                                   "(OSC 9000, VMC 39539, WebSocket 8765).")
    p.add_argument("--model", default="default", help="checkpoint file, or 'default' for the shipped model")
    p.add_argument("--style", help="style name stored in the model, or a BVH exemplar clip (default: the model's first)")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--mic", action="store_true", help="capture from a microphone")
    source.add_argument("--wav", help="replay a sound file")
    source.add_argument("--avatars", metavar="FILE.toml",
                        help="many avatars in one process, each with its own source, style and publishers "
                             "(docs/avatars.md); the file is watched: edit it to add or remove avatars")
    p.add_argument("--device", help="microphone: device index or name substring (see `gesturecast devices`)")
    p.add_argument("--fast", action="store_true", help="WAV replay as fast as possible instead of real time")
    p.add_argument("--loop", action="store_true", help="WAV replay: start again at the end")
    p.add_argument("--osc", nargs="?", const="", metavar="HOST:PORT", help="publish raw OSC (default 127.0.0.1:9000)")
    p.add_argument("--vmc", nargs="?", const="", metavar="HOST:PORT", help="publish VMC (default 127.0.0.1:39539)")
    p.add_argument("--ws", nargs="?", const="", metavar="HOST:PORT", help="serve WebSocket (default 127.0.0.1:8765)")
    p.add_argument("--token", help="WebSocket: require this secret from clients (?token= or Authorization: Bearer); "
                                   f"needed to listen beyond 127.0.0.1 (default: ${TOKEN_VARIABLE}, which keeps it "
                                   "out of the process list)")
    p.add_argument("--record", metavar="OUT.bvh", help="record the stream as BVH (complete even after Ctrl-C)")
    p.add_argument("--root", default="anchored", choices=("free", "anchored", "locked"), help="root motion mode")
    p.add_argument("--seed", type=int, default=0, help="seed of style sampling (with --temperature)")
    p.add_argument("--temperature", type=float, default=0.0,
                   help="start from a sample of the style, mu + T sigma eps (0: its mean, as `generate` without "
                        "--variations; 1: as one of `generate --variations`)")
    p.add_argument("--duration", type=float, help="stop after this many seconds of audio")
    p.add_argument("--skeleton-map", help="skeleton map TOML for VMC retargeting (default: a shipped map that fits)")
    p.add_argument("--no-vmc-root", action="store_true", help="VMC: do not send /VMC/Ext/Root/Pos")
    p.add_argument("--backend", choices=("numpy", "torch", "onnx"),
                   help="what steps the networks: numpy (the default for fp32), torch (the default for int8), or "
                        "onnxruntime (needs gesturecast[onnx])")
    p.add_argument("--precision", default="fp32", choices=("fp32", "int8"),
                   help="fp32, or int8 dynamic quantisation of the generator (torch backend)")
    p.set_defaults(handler=run)
