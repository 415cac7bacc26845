"""Building one live session from user choices: the model, the avatar's skeleton map, the source,
the publishers and the recorder — validating every address and file before anything is opened, and
closing whatever was opened again when a later part fails."""

from __future__ import annotations

import importlib.util
from contextlib import ExitStack, closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, TextIO

import numpy as np

from gesturecast.model.core.atomic import is_stream
from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.expressions import FACE_NAMES
from gesturecast.model.core.humanoid_bones import is_finger_bone
from gesturecast.model.core.input_files import refuse_output_among_inputs
from gesturecast.model.geometry.clip_retarget import covering_retargeter
from gesturecast.model.geometry.retarget import Retargeter
from gesturecast.model.geometry.skeleton_maps import load_skeleton_map
from gesturecast.model.geometry.units import metres_per_unit
from gesturecast.model.inference.backends import StepBackend, make_step_backend
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.energy import check_energy
from gesturecast.stream.live.engine import ControlInbox, ControlSource, Engine, Publisher
from gesturecast.stream.live.face import LiveFace, check_gaze, check_mouth_gain
from gesturecast.stream.live.hands import BODY_BONES, LiveHands
from gesturecast.stream.live.sources import AudioSource, MicSource, WavSource
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from gesturecast.stream.wire.addresses import (
    CONTROL_OSC_PORT,
    DEFAULT_HOST,
    OSC_PORT,
    VMC_PORT,
    WS_PORT,
    parse_hostport,
)
from gesturecast.stream.wire.frame import FINGER_BONES, StreamInfo
from gesturecast.stream.wire.ws_protocol import MAX_NAME_LENGTH

VIEWER_PACKAGE = "gesturecast.web"
#: The most clips a --style-dir may offer (each is encoded at start and listed in every WebSocket hello).
MAX_STYLE_CLIPS = 256
#: Blocks of a WAV replayed with --fast: 16 pose frames of audio at 30 fps, whose features are computed together (one
#: FFT, one filter call). Paced replay keeps the microphone's 10 ms blocks; a file replayed as fast as it goes has no
#: device to mimic, and each block costs a feature push (the poses, and a recording, are the same for any block size;
#: a frame's latency then counts the wait for the block's later frames).
FAST_WAV_BLOCK_MS = 16 * 1000.0 / 30.0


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
    stdin: bool = False  # PCM or a WAV stream on standard input (pcm_sources.StdinSource)
    pcm_format: str | None = None  # --stdin raw PCM: s16le (default) or f32le
    pcm_rate: int | None = None
    pcm_channels: int | None = None
    ws_audio: bool = False  # PCM from a client on the WebSocket server's /audio path
    jitter_ms: float | None = None  # --stdin, --ws-audio: how late audio may come without a gap (None: 40)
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
    face: bool = True  # visemes, blinks and gaze on every wire and beside the recording (--no-face: none)
    listening: bool = True  # nods and a weight shift after 5 s of silence (--no-listening: the model's output as is)
    fingers: bool = True  # procedural finger bones over VMC (--no-fingers: the fingers stay at rest)
    style_dir: str | None = None  # BVH clips remote clients may switch to, by file stem
    energy: float = 1.0  # gesture amplitude about the rest pose (0: still, 1: as generated; a live control too)
    mouth_gain: float = 1.0  # multiplies the mouth's opening and visemes (a live control too)
    gaze: tuple[float, float] = (0.0, 0.0)  # the point the eyes hold, in [-1, 1]² (0, 0: the camera; a live control)
    control_osc: str | None = None  # [HOST:]PORT of the OSC control input (stream/wire/control_osc.py)
    token: str | None = None
    static_dir: Path | None = field(default_factory=packaged_viewer)
    backend: str | None = None  # None: backends.default_backend(precision)
    precision: str = "fp32"
    notes: list[str] = field(default_factory=list)


def pick_skeleton_map(model: PretrainedModel, wanted: str | None) -> Retargeter | None:
    """A retargeter for the model's skeleton: the map asked for, else the shipped map that covers it with the most
    of its joints (ZEGGS: zeggs, not the Mixamo map that also fits its main joints)."""
    if wanted is not None:
        return Retargeter(model.skeleton, load_skeleton_map(wanted))
    return covering_retargeter(model.skeleton)


def load_style_dir(model: PretrainedModel, folder: str) -> tuple[str, ...]:
    """Encode every .bvh clip in `folder` now, before any frame, as a style named by its file stem (so a remote
    control names it and the server never opens a file for a client); returns the names. Errors name the file."""
    root = Path(folder)
    if not root.is_dir():
        raise InputFileError(root, "--style-dir must be a folder of .bvh clips")
    paths = sorted(path for path in root.iterdir() if path.suffix.lower() == ".bvh" and not path.is_dir())
    if not paths:
        raise InputFileError(root, "--style-dir holds no .bvh clips")
    if len(paths) > MAX_STYLE_CLIPS:
        raise InputFileError(root, f"--style-dir holds {len(paths)} clips, more than {MAX_STYLE_CLIPS}")
    names: list[str] = []
    for path in paths:
        name = path.stem
        if not name.isprintable() or len(name) > MAX_NAME_LENGTH:
            raise InputFileError(
                path, f"a style clip's name (its file stem) must be 1..{MAX_NAME_LENGTH} printable characters"
            )
        if name in names:
            raise InputFileError(path, f"two clips in --style-dir are named {name!r}")
        model.add_style_clip(name, path)
        names.append(name)
    return tuple(names)


class SharedModel:
    """A loaded model as the sessions of one process share it: its step backend (so its avatars are stepped in
    one batch) and one retargeter per skeleton map (so their frames are retargeted in one call), each made once."""

    def __init__(self, model: PretrainedModel, backend: StepBackend) -> None:
        self.model, self.backend = model, backend
        self._retargeters: dict[str | None, Retargeter | None] = {}

    @classmethod
    def load(cls, checkpoint: str, backend: str | None = None, precision: str = "fp32") -> SharedModel:
        """Load a checkpoint ("default": the shipped model) with the step backend asked for (see make_step_backend)."""
        model = PretrainedModel.load(checkpoint)
        return cls(model, make_step_backend(model, backend, precision))

    def retargeter(self, wanted: str | None) -> Retargeter | None:
        """The retargeter of skeleton map `wanted` (None: the first shipped map that fits), made on first use."""
        if wanted not in self._retargeters:
            self._retargeters[wanted] = pick_skeleton_map(self.model, wanted)
        return self._retargeters[wanted]


@dataclass(frozen=True)
class Endpoints:
    """Where a session publishes: the OSC and VMC destinations, and the WebSocket and viewer URLs it listens on
    (with the port it bound); `token`: whether WebSocket clients must present one."""

    osc: tuple[str, int] | None = None
    vmc: tuple[str, int] | None = None
    ws_url: str | None = None
    viewer_url: str | None = None
    token: bool = False
    audio_url: str | None = None  # where an agent sends its speech (--ws-audio)
    control_osc: tuple[str, int] | None = None  # where the OSC control input listens

    def lines(self) -> list[str]:
        """The lines printed when the session starts, one per transport."""
        lines = []
        if self.osc:
            lines.append(f"raw OSC   -> udp://{self.osc[0]}:{self.osc[1]}")
        if self.vmc:
            lines.append(f"VMC       -> udp://{self.vmc[0]}:{self.vmc[1]}")
        if self.ws_url:
            lines.append(
                f"WebSocket -> {self.ws_url}"
                + (f"  (viewer: {self.viewer_url})" if self.viewer_url else "")
                + ("  (clients must present the token)" if self.token else "")
            )
        if self.audio_url:
            lines.append(f"audio     <- {self.audio_url}  (PCM from an agent: docs/agent-audio.md)")
        if self.control_osc:
            host, port = self.control_osc
            lines.append(f"controls  <- udp://{host}:{port}  (OSC /gesturecast/style, energy, mouth_gain, gaze)")
        return lines


def stream_info(
    model: PretrainedModel,
    retargeter: Retargeter | None,
    clips: tuple[str, ...] = (),
    face: bool = True,
    fingers: bool = True,
) -> StreamInfo:
    """The stream description every receiver gets (metres); its styles, the model's and then `clips`, are the only
    names a remote control may give; `face`: whether frames carry the face channels; `fingers`: whether they carry
    procedural fingers (only where the humanoid bones have none of their own)."""
    skeleton = model.skeleton
    scale = metres_per_unit(skeleton.units)
    return StreamInfo(
        joint_names=skeleton.names,
        parents=skeleton.parents,
        rest_offsets=skeleton.offsets * scale,
        fps=model.fps,
        styles=tuple(model.styles) + clips,
        humanoid_bones=retargeter.bone_names if retargeter is not None else (),
        face=FACE_NAMES if face else (),
        fingers=FINGER_BONES if fingers and has_procedural_fingers(retargeter) else (),
    )


def has_procedural_fingers(retargeter: Retargeter | None) -> bool:
    """Whether a stream of these humanoid bones can carry procedural fingers: it has the arms and hips they read
    and no finger bones of its own."""
    if retargeter is None or any(is_finger_bone(name) for name in retargeter.bone_names):
        return False
    return all(bone in retargeter.bone_names for bone in BODY_BONES)


def recorded_finger_joints(model: PretrainedModel, retargeter: Retargeter | None) -> tuple[tuple[int, int], ...]:
    """(finger bone k of FINGER_BONES, joint j of the model's full skeleton) for each finger joint a recording can
    carry: one the skeleton map names that the model drops, on a map whose rest is a T-pose in the Frame's own axes,
    so a procedural finger rotation (relative to the hand or the finger's previous bone) is that joint's local
    rotation as it is; () otherwise."""
    if retargeter is None or retargeter.skeleton_map.tpose != "rest":
        return ()
    if not np.allclose(np.abs(retargeter.axes), [1.0, 0.0, 0.0, 0.0]):
        return ()
    names, kept = model.full_skeleton.names, set(model.skeleton.names)
    chains = dict(retargeter.skeleton_map.optional_bones)
    pairs = []
    for k, bone in enumerate(FINGER_BONES):
        chain = chains.get(bone, ())
        if len(chain) == 1 and chain[0] in names and chain[0] not in kept:
            pairs.append((k, names.index(chain[0])))
    return tuple(pairs)


def open_source(options: SessionOptions) -> AudioSource:
    """The microphone, the WAV replay, or PCM from another program (standard input, the WebSocket /audio path)."""
    if sum((options.mic, options.wav is not None, options.stdin, options.ws_audio)) != 1:
        raise GesturecastError("give exactly one audio source: --mic, --wav FILE, --stdin or --ws-audio")
    if options.stdin or options.ws_audio:
        from gesturecast.stream.live.pcm_sources import open_pcm_source

        return open_pcm_source(options)
    if options.mic:
        device: int | str | None = (
            int(options.device) if options.device and options.device.isdigit() else options.device
        )
        return MicSource(device)
    if options.fast:
        return WavSource(options.wav, realtime=False, loop=options.loop, block_ms=FAST_WAV_BLOCK_MS)
    return WavSource(options.wav, realtime=True, loop=options.loop)


def build_engine(
    options: SessionOptions,
    shared: SharedModel | None = None,
    *,
    status: TextIO | None | Literal["stderr"] = "stderr",
    progress: bool = True,
) -> tuple[Engine, Endpoints]:
    """Open everything the options ask for; returns the engine and the addresses it publishes to.
    `shared`: an already loaded model with its step backend and retargeters (many avatars), instead of loading
    options.model; `status`, `progress`: see Engine. On any error, whatever was opened is closed again."""
    addresses = {
        "osc": parse_hostport(options.osc, DEFAULT_HOST, OSC_PORT) if options.osc is not None else None,
        "vmc": parse_hostport(options.vmc, DEFAULT_HOST, VMC_PORT) if options.vmc is not None else None,
        "ws": parse_hostport(options.ws, DEFAULT_HOST, WS_PORT) if options.ws is not None else None,
    }
    control_osc = (
        parse_hostport(options.control_osc, DEFAULT_HOST, CONTROL_OSC_PORT) if options.control_osc is not None else None
    )
    if options.mouth_gain != 1.0 and not options.face:
        raise GesturecastError("--mouth-gain scales the face: it cannot go with --no-face")
    check_energy(options.energy)
    if tuple(options.gaze) != (0.0, 0.0) and not options.face:
        raise GesturecastError("--gaze moves the face's eyes: it cannot go with --no-face")
    check_mouth_gain(options.mouth_gain)
    check_gaze(*options.gaze)
    if addresses["ws"] is not None:
        from gesturecast.stream.wire.ws_access import check_exposure

        check_exposure(addresses["ws"][0], options.token)
    elif options.token is not None:
        raise GesturecastError("--token protects the WebSocket server: give --ws HOST:PORT too")
    if options.ws_audio and addresses["ws"] is None:
        raise GesturecastError("--ws-audio takes audio on the WebSocket server: give --ws [HOST:PORT] too")
    if options.record:
        clip = options.style if options.style and options.style.endswith(".bvh") else None
        refuse_output_among_inputs(options.record, [options.wav, clip])
    shared = SharedModel.load(options.model, options.backend, options.precision) if shared is None else shared
    model = shared.model
    clips = load_style_dir(model, options.style_dir) if options.style_dir is not None else ()
    style = options.style or next(iter(model.styles), None)
    if style is None:
        raise GesturecastError(f"{model.path} has no named styles: give --style CLIP.bvh")
    generator = StreamingGenerator(
        model,
        style,
        seed=options.seed,
        temperature=options.temperature,
        root_mode=options.root,
        backend=shared.backend,
        energy=options.energy,
        listening=options.listening,
    )
    retargeter = shared.retargeter(options.skeleton_map)
    if addresses["vmc"] is not None and retargeter is None:
        raise GesturecastError(
            f"no skeleton map fits the model's skeleton ({model.skeleton.names[:4]}...): "
            "give --skeleton-map FILE.toml for VMC"
        )
    info = stream_info(model, retargeter, clips, options.face, options.fingers)
    inbox = ControlInbox()
    with ExitStack() as opened:
        from gesturecast.stream.live.recorder import BvhRecorder

        recorder = None
        if options.record:
            recorder = opened.enter_context(
                closing(
                    BvhRecorder(
                        options.record,
                        model.skeleton,
                        model.full_skeleton,
                        model.fps,
                        finger_joints=recorded_finger_joints(model, retargeter) if info.fingers else (),
                    )
                )
            )
        face_track = None
        if options.record and options.face and not is_stream(options.record):
            from gesturecast.stream.live.face_track import FaceTrack, face_track_path

            face_track = opened.enter_context(closing(FaceTrack(face_track_path(options.record), info.face)))
        publishers: list[Publisher] = []
        if addresses["osc"]:
            from gesturecast.stream.wire.osc_publisher import OscPublisher

            publishers.append(opened.enter_context(closing(OscPublisher(*addresses["osc"], info=info))))
        if addresses["vmc"]:
            from gesturecast.stream.wire.vmc_publisher import VmcPublisher

            publishers.append(
                opened.enter_context(
                    closing(VmcPublisher(*addresses["vmc"], info=info, send_positions=options.vmc_root))
                )
            )
        source = opened.enter_context(open_source(options)) if options.ws_audio else None
        ws_url = viewer_url = None
        if addresses["ws"]:
            from gesturecast.stream.wire.ws_server import WebSocketServer

            ws_server = opened.enter_context(
                closing(
                    WebSocketServer(
                        *addresses["ws"],
                        info=info,
                        static_dir=options.static_dir,
                        on_control=inbox.submit,
                        token=options.token,
                        audio=getattr(source, "feed", None),
                        audio_realtime=not options.fast,
                    )
                )
            )
            ws_server.start()
            publishers.append(ws_server)
            ws_url = f"ws://{ws_server.host}:{ws_server.port}/"
            viewer_url = f"http://{ws_server.host}:{ws_server.port}/" if options.static_dir else None
        control_sources: list[ControlSource] = []
        if control_osc is not None:
            from gesturecast.stream.wire.control_osc import OscControlListener

            listener = opened.enter_context(closing(OscControlListener(*control_osc, styles=info.styles)))
            control_sources.append(listener)
            control_osc = (listener.host, listener.port)
        source = source if source is not None else opened.enter_context(open_source(options))
        pace = options.mic or not options.fast  # real-time sources get a steady 1/fps send clock
        face = (
            LiveFace(model.fps, options.seed, mouth_gain=options.mouth_gain, gaze=options.gaze)
            if options.face
            else None
        )
        engine = Engine(
            source,
            generator,
            info,
            publishers,
            retargeter,
            recorder,
            inbox,
            status=status,
            pace=pace,
            progress=progress,
            face=face,
            face_track=face_track,
            control_sources=control_sources,
            hands=LiveHands.for_retargeter(retargeter, model.fps, seed=options.seed) if info.fingers else None,
        )
        opened.pop_all()  # the engine owns them now
    audio_url = f"{ws_url.rstrip('/')}/audio" if options.ws_audio and ws_url else None
    return engine, Endpoints(
        addresses["osc"], addresses["vmc"], ws_url, viewer_url, options.token is not None, audio_url, control_osc
    )
