"""Building one live session from user choices: the model, the avatar's skeleton map, the source,
the publishers and the recorder — validating every address and file before anything is opened."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from pathlib import Path

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.engine import ControlInbox, Engine, Publisher
from gesturecast.stream.wire.frame import StreamInfo, parse_hostport
from gesturecast.stream.live.generator import UNITS_PER_METRE, StreamingGenerator, make_step_backend
from gesturecast.stream.live.retarget import Retargeter, load_skeleton_map, shipped_skeleton_maps
from gesturecast.stream.live.sources import AudioSource, MicSource, WavSource

DEFAULT_HOST = "127.0.0.1"
OSC_PORT = 9000
VMC_PORT = 39539
WS_PORT = 8765
VIEWER_PACKAGE = "gesturecast.web"


def packaged_viewer() -> Path | None:
    """The browser viewer's folder (package data `gesturecast.web`, from clients/web), or None if not installed."""
    spec = importlib.util.find_spec(VIEWER_PACKAGE)
    locations = spec.submodule_search_locations if spec is not None else None
    folders = [Path(entry) for entry in locations or ()]
    return next((folder for folder in folders if (folder / "index.html").is_file()), None)


@dataclass
class SessionOptions:
    """Everything `gesturecast stream` (and `demo`) can be asked for."""

    model: str = "default"
    style: str | None = None
    wav: str | None = None
    mic: bool = False
    device: str | None = None
    fast: bool = False
    loop: bool = False
    osc: str | None = None
    vmc: str | None = None
    ws: str | None = None
    record: str | None = None
    root: str = "anchored"
    seed: int = 0
    temperature: float = 0.0
    skeleton_map: str | None = None
    vmc_root: bool = True
    token: str | None = None
    static_dir: Path | None = field(default_factory=packaged_viewer)
    backend: str | None = None  # None: generator.default_backend(precision)
    precision: str = "fp32"
    notes: list[str] = field(default_factory=list)


def pick_skeleton_map(model: PretrainedModel, wanted: str | None) -> Retargeter | None:
    """A retargeter for the model's skeleton: the map asked for, else the first shipped map that fits."""
    if wanted is not None:
        return Retargeter(model.skeleton, load_skeleton_map(wanted))
    for name in shipped_skeleton_maps():
        try:
            return Retargeter(model.skeleton, load_skeleton_map(name))
        except GesturecastError:
            continue
    return None


def stream_info(model: PretrainedModel, retargeter: Retargeter | None) -> StreamInfo:
    """The stream description every receiver gets (metres)."""
    skeleton = model.skeleton
    scale = 1.0 / UNITS_PER_METRE.get(skeleton.units, 100.0)
    return StreamInfo(joint_names=skeleton.names, parents=skeleton.parents, rest_offsets=skeleton.offsets * scale,
                      fps=model.fps, styles=tuple(model.styles),
                      humanoid_bones=retargeter.bone_names if retargeter is not None else ())


def open_source(options: SessionOptions) -> AudioSource:
    """The microphone or the WAV replay."""
    if options.mic == (options.wav is not None):
        raise GesturecastError("give exactly one audio source: --mic or --wav FILE")
    if options.mic:
        device: int | str | None = int(options.device) if options.device and options.device.isdigit() else options.device
        return MicSource(device)
    return WavSource(options.wav, realtime=not options.fast, loop=options.loop)


def build_engine(options: SessionOptions, model: PretrainedModel | None = None) -> tuple[Engine, list[str]]:
    """Open everything the options ask for; returns the engine and lines describing where it publishes.
    `model`: an already loaded model to share (many avatars), instead of loading options.model.
    On any error, whatever was opened is closed again."""
    addresses = {
        "osc": parse_hostport(options.osc, DEFAULT_HOST, OSC_PORT) if options.osc is not None else None,
        "vmc": parse_hostport(options.vmc, DEFAULT_HOST, VMC_PORT) if options.vmc is not None else None,
        "ws": parse_hostport(options.ws, DEFAULT_HOST, WS_PORT) if options.ws is not None else None,
    }
    if addresses["ws"] is not None:
        from gesturecast.stream.wire.ws_server import check_exposure

        check_exposure(addresses["ws"][0], options.token)
    elif options.token is not None:
        raise GesturecastError("--token protects the WebSocket server: give --ws HOST:PORT too")
    model = PretrainedModel.load(options.model) if model is None else model
    style = options.style or next(iter(model.styles), None)
    if style is None:
        raise GesturecastError(f"{model.path} has no named styles: give --style CLIP.bvh")
    generator = StreamingGenerator(model, style, seed=options.seed, temperature=options.temperature,
                                   root_mode=options.root,
                                   backend=make_step_backend(model, options.backend, options.precision))
    retargeter = pick_skeleton_map(model, options.skeleton_map)
    if addresses["vmc"] is not None and retargeter is None:
        raise GesturecastError(f"no skeleton map fits the model's skeleton ({model.skeleton.names[:4]}...): "
                               "give --skeleton-map FILE.toml for VMC")
    info = stream_info(model, retargeter)
    inbox = ControlInbox()
    opened: list[object] = []
    lines: list[str] = []
    try:
        from gesturecast.stream.live.recorder import BvhRecorder

        recorder = None
        if options.record:
            recorder = BvhRecorder(options.record, model.skeleton, model.full_skeleton, model.fps)
            opened.append(recorder)
        publishers: list[Publisher] = []
        if addresses["osc"]:
            from gesturecast.stream.wire.osc_publisher import OscPublisher

            publishers.append(OscPublisher(*addresses["osc"], info=info))
            lines.append(f"raw OSC   -> udp://{addresses['osc'][0]}:{addresses['osc'][1]}")
        if addresses["vmc"]:
            from gesturecast.stream.wire.vmc_publisher import VmcPublisher

            publishers.append(VmcPublisher(*addresses["vmc"], info=info, send_positions=options.vmc_root))
            lines.append(f"VMC       -> udp://{addresses['vmc'][0]}:{addresses['vmc'][1]}")
        if addresses["ws"]:
            from gesturecast.stream.wire.ws_server import WebSocketServer

            ws_server = WebSocketServer(*addresses["ws"], info=info, static_dir=options.static_dir,
                                        on_control=inbox.submit, token=options.token)
            publishers.append(ws_server)
            ws_server.start()
            lines.append(f"WebSocket -> ws://{ws_server.host}:{ws_server.port}/"
                         + (f"  (viewer: http://{ws_server.host}:{ws_server.port}/)" if options.static_dir else "")
                         + ("  (clients must present the token)" if options.token else ""))
        opened.extend(publishers)
        source = open_source(options)
    except BaseException:
        for thing in opened:
            thing.close()
        raise
    pace = options.mic or not options.fast  # real-time sources get a steady 1/fps send clock
    return Engine(source, generator, info, publishers, retargeter, recorder, inbox, pace=pace), lines
