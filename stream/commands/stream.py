"""Live streaming (`gesturecast stream`)."""

from __future__ import annotations

import argparse

from gesturecast.model.inference.backends import BACKENDS, PRECISIONS
from gesturecast.stream.wire.addresses import (
    CONTROL_OSC_PORT,
    DEFAULT_HOST,
    OSC_PORT,
    TOKEN_VARIABLE,
    VMC_PORT,
    WS_PORT,
)

#: Flags that belong to one avatar: with --avatars each avatar sets them in the file.
SINGLE_AVATAR_FLAGS = ("osc", "vmc", "ws", "record", "style", "token", "skeleton_map", "style_dir")


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    if args.avatars is not None:
        return _run_avatars(args)
    import os

    from gesturecast.stream.commands._options import check_range, check_seed, parse_point
    from gesturecast.stream.commands._signals import stop_on_signals
    from gesturecast.stream.live.session import SessionOptions, build_engine
    from gesturecast.stream.wire.ws_protocol import MAX_ENERGY, MAX_GAZE, MAX_MOUTH_GAIN

    check_temperature(args.temperature)
    check_pcm_flags(args)

    options = SessionOptions(
        model=args.model,
        style=args.style,
        wav=args.wav,
        mic=args.mic,
        device=args.device,
        stdin=args.stdin,
        pcm_format=args.pcm_format,
        pcm_rate=args.rate,
        pcm_channels=args.channels,
        ws_audio=args.ws_audio,
        jitter_ms=args.jitter_ms,
        fast=args.fast,
        loop=args.loop,
        osc=args.osc,
        vmc=args.vmc,
        ws=args.ws,
        record=args.record,
        root=args.root,
        seed=check_seed(args.seed),
        temperature=args.temperature,
        skeleton_map=args.skeleton_map,
        style_dir=args.style_dir,
        energy=check_range("--energy", 1.0 if args.energy is None else args.energy, MAX_ENERGY),
        mouth_gain=check_range("--mouth-gain", 1.0 if args.mouth_gain is None else args.mouth_gain, MAX_MOUTH_GAIN),
        gaze=(0.0, 0.0) if args.gaze is None else parse_point("--gaze", args.gaze, MAX_GAZE),
        control_osc=args.control_osc,
        vmc_root=not args.no_vmc_root,
        face=not args.no_face,
        listening=not args.no_listening,
        fingers=not args.no_fingers,
        backend=args.backend,
        precision=args.precision,
        token=args.token or os.environ.get(TOKEN_VARIABLE),
    )
    engine, endpoints = build_engine(options)
    stop = stop_on_signals()
    for line in endpoints.lines():
        print(line, flush=True)
    summary = engine.run(duration=args.duration, stop=stop)
    print(summary.text(), flush=True)
    return 1 if summary.recording_incomplete else 0


def check_temperature(temperature: float) -> None:
    """Refuse a --temperature that is not a number from 0 to MAX_TEMPERATURE (inf made every pose NaN)."""
    import math

    from gesturecast.model.core.errors import GesturecastError
    from gesturecast.stream.wire.ws_protocol import MAX_TEMPERATURE

    if not (math.isfinite(temperature) and 0.0 <= temperature <= MAX_TEMPERATURE):
        raise GesturecastError(f"--temperature must be a number from 0 to {MAX_TEMPERATURE:g}, got {temperature}")


def check_pcm_flags(args: argparse.Namespace) -> None:
    """Refuse the PCM flags beside a source they do not describe (they would be silently ignored)."""
    from gesturecast.model.core.errors import GesturecastError

    for flag, value in (("--format", args.pcm_format), ("--rate", args.rate), ("--channels", args.channels)):
        if value is not None and not args.stdin:
            raise GesturecastError(f"{flag} describes raw PCM on standard input: give --stdin too")
    if args.jitter_ms is not None and not (args.stdin or args.ws_audio):
        raise GesturecastError("--jitter-ms is for --stdin and --ws-audio")


def _run_avatars(args: argparse.Namespace) -> int:
    """`gesturecast stream --avatars FILE.toml`: run the avatars file until it ends or Ctrl-C. --no-face,
    --no-fingers, --no-listening, --energy, --mouth-gain and --gaze are the defaults of avatars that do not set them;
    --control-osc is one control port for all the avatars."""
    from gesturecast.model.core.errors import GesturecastError
    from gesturecast.stream.commands._options import check_range, parse_point
    from gesturecast.stream.commands._signals import stop_on_signals
    from gesturecast.stream.live.avatars import AvatarRunner, LiveSettings, summary_text
    from gesturecast.stream.wire.addresses import parse_hostport
    from gesturecast.stream.wire.ws_protocol import MAX_ENERGY, MAX_GAZE, MAX_MOUTH_GAIN

    given = [flag for flag in SINGLE_AVATAR_FLAGS if getattr(args, flag, None) is not None]
    if given:
        raise GesturecastError(f"--{given[0].replace('_', '-')} is per avatar with --avatars: set it in the file")
    if args.no_face and args.mouth_gain is not None:
        raise GesturecastError("--mouth-gain scales the face: it cannot go with --no-face")
    if args.no_face and args.gaze is not None:
        raise GesturecastError("--gaze moves the face's eyes: it cannot go with --no-face")
    defaults = LiveSettings(
        face=not args.no_face,
        fingers=not args.no_fingers,
        listening=not args.no_listening,
        energy=check_range("--energy", 1.0 if args.energy is None else args.energy, MAX_ENERGY),
        mouth_gain=check_range("--mouth-gain", 1.0 if args.mouth_gain is None else args.mouth_gain, MAX_MOUTH_GAIN),
        gaze=(0.0, 0.0) if args.gaze is None else parse_point("--gaze", args.gaze, MAX_GAZE),
    )
    control_osc = (
        parse_hostport(args.control_osc, DEFAULT_HOST, CONTROL_OSC_PORT) if args.control_osc is not None else None
    )
    runner = AvatarRunner(
        args.avatars,
        model=args.model,
        defaults=defaults,
        fast=args.fast,
        duration=args.duration,
        backend=args.backend,
        precision=args.precision,
        control_osc=control_osc,
    )
    stop = stop_on_signals()
    for line in runner.lines:
        print(line, flush=True)
    summaries = runner.run(stop)
    print(summary_text(summaries), flush=True)
    return 1 if any(summary.recording_incomplete for summary in summaries.values()) else 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this command's parser to the `gesturecast` subcommands."""
    p = sub.add_parser(
        "stream",
        help="stream poses live from a microphone, a WAV replay or an agent's audio (stdin, WebSocket)",
        description=f"A bare --osc, --vmc or --ws uses {DEFAULT_HOST} and the default port "
        f"(OSC {OSC_PORT}, VMC {VMC_PORT}, WebSocket {WS_PORT}).",
    )
    p.add_argument("--model", default="default", help="checkpoint file, or 'default' for the shipped model")
    p.add_argument(
        "--style", help="style name stored in the model, or a BVH exemplar clip (default: the model's first)"
    )
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--mic", action="store_true", help="capture from a microphone")
    source.add_argument("--wav", help="replay a sound file")
    source.add_argument(
        "--stdin",
        action="store_true",
        help="PCM from standard input, e.g. a TTS pipe (raw: give --rate; a WAV stream carries its own format)",
    )
    source.add_argument(
        "--ws-audio",
        action="store_true",
        help="PCM from a client on the WebSocket server's /audio path (needs --ws; silence while none comes)",
    )
    source.add_argument(
        "--avatars",
        metavar="FILE.toml",
        help="many avatars in one process, each with its own source, style and publishers "
        "(docs/avatars.md); the file is watched: edit it to add or remove avatars",
    )
    p.add_argument(
        "--style-dir",
        metavar="DIR",
        help="offer the .bvh clips in DIR as styles WebSocket clients may switch to, named by file stem "
        "(encoded at start; clients can name no other file)",
    )
    p.add_argument("--device", help="microphone: device index or name substring (see `gesturecast devices`)")
    p.add_argument(
        "--fast",
        action="store_true",
        help="WAV replay, --stdin or --ws-audio as fast as the audio comes instead of real time",
    )
    p.add_argument(
        "--format", dest="pcm_format", choices=("s16le", "f32le"), help="--stdin raw PCM sample format (default s16le)"
    )
    p.add_argument("--rate", type=int, metavar="HZ", help="--stdin raw PCM sample rate")
    p.add_argument("--channels", type=int, metavar="N", help="--stdin raw PCM interleaved channels (default 1)")
    p.add_argument(
        "--jitter-ms",
        type=float,
        metavar="MS",
        help="--stdin, --ws-audio: how late audio may come before a gap of silence fills in (default 40)",
    )
    p.add_argument("--loop", action="store_true", help="WAV replay: start again at the end")
    p.add_argument(
        "--osc", nargs="?", const="", metavar="HOST:PORT", help=f"publish raw OSC (default {DEFAULT_HOST}:{OSC_PORT})"
    )
    p.add_argument(
        "--vmc", nargs="?", const="", metavar="HOST:PORT", help=f"publish VMC (default {DEFAULT_HOST}:{VMC_PORT})"
    )
    p.add_argument(
        "--ws", nargs="?", const="", metavar="HOST:PORT", help=f"serve WebSocket (default {DEFAULT_HOST}:{WS_PORT})"
    )
    p.add_argument(
        "--token",
        help="WebSocket: require this secret from clients (?token= or Authorization: Bearer); "
        f"needed to listen beyond {DEFAULT_HOST} (default: ${TOKEN_VARIABLE}, which keeps it "
        "out of the process list)",
    )
    p.add_argument("--record", metavar="OUT.bvh", help="record the stream as BVH (complete even after Ctrl-C)")
    p.add_argument("--root", default="anchored", choices=("free", "anchored", "locked"), help="root motion mode")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the model's gesture choices and of style sampling (--temperature)"
    )
    p.add_argument(
        "--temperature",
        type=float,
        default=0.0,
        help="start from a sample of the style, mu + T sigma eps (0: its mean, as `generate` without "
        "--variations; 1: as one of `generate --variations`)",
    )
    p.add_argument(
        "--energy",
        type=float,
        metavar="F",
        help="gesture amplitude, 0 (still: the rest pose, breathing) to 1.5 (larger); default 1, the motion as "
        "generated (a live control too: docs/drive-your-avatar.md; with --avatars: for avatars without energy = F)",
    )
    p.add_argument(
        "--mouth-gain",
        type=float,
        metavar="F",
        help="multiply the mouth's opening and visemes, 0 to 2 (default 1; a live control too; with --avatars: for "
        "avatars without mouth_gain = F)",
    )
    p.add_argument(
        "--gaze",
        metavar="X,Y",
        help="the point the eyes hold instead of the camera, X (towards the avatar's own left) and Y (up) each -1 "
        "to 1; default 0,0, the camera; write a negative X as --gaze=-0.5,0 (a live control too; with --avatars: for "
        "avatars without gaze = [X, Y])",
    )
    p.add_argument(
        "--control-osc",
        nargs="?",
        const="",
        metavar="[HOST:]PORT",
        help="listen for OSC controls (/gesturecast/style s, /gesturecast/energy f, /gesturecast/mouth_gain f, "
        f"/gesturecast/gaze ff) on UDP (default {DEFAULT_HOST}:{CONTROL_OSC_PORT}); with --avatars one port for "
        "all: /gesturecast/avatar/NAME/energy f (and style, mouth_gain, gaze) for the avatar NAME, the plain "
        "addresses for every avatar",
    )
    p.add_argument("--duration", type=float, help="stop after this many seconds of audio")
    p.add_argument("--skeleton-map", help="skeleton map TOML for VMC retargeting (default: a shipped map that fits)")
    p.add_argument("--no-vmc-root", action="store_true", help="VMC: do not send /VMC/Ext/Root/Pos")
    p.add_argument(
        "--no-face",
        action="store_true",
        help="send no face (visemes, blinks, gaze) on any wire nor beside --record: for receivers that do their "
        "own lip-sync (with --avatars: for avatars without face = true|false)",
    )
    p.add_argument(
        "--no-fingers",
        action="store_true",
        help="VMC: send no finger bones (by default the fingers are posed from the arm motion: a relaxed curl, an "
        "open palm when presenting, a looser curl on beats, sometimes pointing; with --avatars: for avatars without "
        "fingers = true|false)",
    )
    p.add_argument(
        "--no-listening",
        action="store_true",
        help="no listening state: by default, after 5 s of silence the avatar nods now and then and shifts its "
        "weight, and leaves that within 0.3 s of speech (with --avatars: for avatars without listening = true|false)",
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        help="what steps the networks: numpy (the default), torch, or onnxruntime (fp32 only; needs gesturecast[onnx])",
    )
    p.add_argument(
        "--precision",
        default="fp32",
        choices=PRECISIONS,
        help="fp32, or int8 dynamic quantisation of the generator's GRU cells and output (numpy backend: onnxruntime's "
        "int8 kernels; torch backend: torch's)",
    )
    p.set_defaults(handler=run)
