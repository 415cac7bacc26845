"""Model, loss, training and data settings: frozen dataclasses read from TOML and stored in checkpoints.

Every key a TOML file may hold is a field here and is read by some part of the project; an unknown
key is an error, so a misspelt setting never silently falls back to its default. A file may start from
another (`extends = "small"`) and set only what it changes; its name is its own, never inherited.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any, get_type_hints

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.toml_file import parse_toml, read_toml_text

CONFIG_PACKAGE = "gesturecast.configs"
#: Top-level key naming the config a file changes: a shipped config's name, or a path relative to the file's folder.
EXTENDS_KEY = "extends"


def _require(ok: bool, problem: str) -> None:
    """Raise a GesturecastError with `problem` unless `ok` (value checks in __post_init__)."""
    if not ok:
        raise GesturecastError(problem)


@dataclass(frozen=True)
class SpeechEncoderConfig:
    """Causal speech encoder: Conv1d(kernel_1) -> ELU -> Conv1d(kernel_2) -> ELU -> frame-wise Linear."""

    in_dim: int = 81
    channels: int = 64
    kernel_1: int = 3
    kernel_2: int = 31
    out_dim: int = 64
    dropout: float = 0.2

    def __post_init__(self) -> None:
        _require(
            min(self.in_dim, self.channels, self.kernel_1, self.kernel_2, self.out_dim) >= 1,
            "speech_encoder sizes and kernels must be >= 1",
        )
        _require(0.0 <= self.dropout < 1.0, "speech_encoder.dropout must be in [0, 1)")

    @property
    def receptive_field(self) -> int:
        """Frames of audio features one speech embedding depends on (the current one included)."""
        return self.kernel_1 + self.kernel_2 - 1


@dataclass(frozen=True)
class StyleEncoderConfig:
    """Variational style encoder: 2x[Conv1d -> dropout -> ReLU -> LayerNorm] -> BiGRU -> Linear -> mu, logvar."""

    conv_channels: int = 512
    kernel: int = 3
    gru_size: int = 512
    latent_dim: int = 64
    dropout: float = 0.2

    def __post_init__(self) -> None:
        _require(min(self.conv_channels, self.gru_size, self.latent_dim) >= 1, "style_encoder sizes must be >= 1")
        _require(self.kernel >= 1 and self.kernel % 2 == 1, "style_encoder.kernel must be odd (symmetric padding)")
        _require(0.0 <= self.dropout < 1.0, "style_encoder.dropout must be in [0, 1)")


@dataclass(frozen=True)
class GeneratorConfig:
    """Autoregressive gesture generator: `layers` GRU cells of `gru_size`, FiLM on each layer's output."""

    gru_size: int = 1024
    layers: int = 2
    dropout: float = 0.0
    #: Size of the choice latent (model/nets/choices.py); 0 is the paper's deterministic generator.
    choice_dim: int = 0
    #: Frames per choice segment, frames over which a new choice is crossfaded in, width of its posterior encoder.
    choice_frames: int = 30
    choice_blend: int = 8
    choice_channels: int = 128
    #: Width of the learned prior of the choice latent given the style (ChoicePrior); 0 draws from N(0, I).
    choice_prior_channels: int = 0
    #: Whether the last of the choice_dim values is the segment's measured hand share (model/features/hand_share.py)
    #: instead of a learned one, so the generator is told which hand moves.
    hand_choice: bool = False

    def __post_init__(self) -> None:
        _require(self.gru_size >= 1 and self.layers >= 1, "generator.gru_size and generator.layers must be >= 1")
        _require(0.0 <= self.dropout < 1.0, "generator.dropout must be in [0, 1)")
        _require(self.choice_dim >= 0, "generator.choice_dim must be >= 0")
        _require(self.choice_prior_channels >= 0, "generator.choice_prior_channels must be >= 0")
        _require(not self.hand_choice or self.choice_dim >= 2, "generator.hand_choice needs choice_dim >= 2")
        _require(
            min(self.choice_frames, self.choice_blend, self.choice_channels) >= 1
            and self.choice_blend <= self.choice_frames,
            "generator.choice_frames, choice_blend and choice_channels must be >= 1, choice_blend <= choice_frames",
        )


@dataclass(frozen=True)
class LossConfig:
    """Weights of each loss term (MAE terms, facing term, speed, acceleration, place, turn and mirror profiles, KL) and
    the KL annealing length in steps."""

    local_pos: float = 1.0
    local_rot: float = 1.0
    local_vel: float = 1.0
    local_ang_vel: float = 1.0
    world_pos: float = 1.0
    world_vel: float = 1.0
    fd_vel: float = 1.0
    facing: float = 1.0
    speed_profile: float = 0.0
    accel_profile: float = 0.0
    place_profile: float = 0.0
    turn_profile: float = 0.0
    mirror_profile: float = 0.0
    kl: float = 0.01
    kl_anneal_steps: int = 10000
    #: KL weight of the choice latent (annealed like `kl`), per segment.
    choice_kl: float = 0.05
    #: Whether the choice KL goes towards the learned prior p(z | style) (trained with the rest, the style code
    #: rewarded for predicting where the choices lie) instead of N(0, I); needs generator.choice_prior_channels.
    choice_prior_kl: bool = False

    def __post_init__(self) -> None:
        weights = [getattr(self, f.name) for f in dataclasses.fields(self) if f.type == "float"]
        _require(min(weights) >= 0.0, "loss weights must be >= 0")
        _require(self.kl_anneal_steps >= 0, "loss.kl_anneal_steps must be >= 0")


#: Where a training window's style clip comes from (TrainConfig.style_clip, dataset.WindowSampler).
STYLE_CLIPS = ("containing", "elsewhere")


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser schedule, batch shape (windows of `window` frames, style clips of style_min..style_max frames taken
    as `style_clip` says: "containing" the window, as the paper does, or "elsewhere" in the same take) and I/O
    cadence."""

    lr: float = 1e-4
    lr_decay: float = 0.995
    decay_every: int = 1000
    batch: int = 32
    window: int = 128
    style_min: int = 128
    style_max: int = 256
    style_clip: str = "containing"
    steps: int = 100000
    grad_clip: float = 1.0
    log_every: int = 100
    checkpoint_every: int = 5000
    seed: int = 1234
    #: Training windows whose choice posteriors the prior is fitted to once training ends (training/choice_prior.py).
    choice_prior_windows: int = 4096

    def __post_init__(self) -> None:
        _require(self.lr > 0.0 and 0.0 < self.lr_decay <= 1.0, "train.lr must be > 0 and train.lr_decay in (0, 1]")
        _require(
            min(self.decay_every, self.batch, self.window, self.steps, self.log_every, self.checkpoint_every) >= 1
            and self.choice_prior_windows >= 0,
            "train counts and sizes must be >= 1 (choice_prior_windows >= 0)",
        )
        _require(
            self.window <= self.style_min <= self.style_max,
            "train needs window <= style_min <= style_max (a style clip can contain the target window)",
        )
        _require(self.style_clip in STYLE_CLIPS, f"train.style_clip must be one of {', '.join(STYLE_CLIPS)}")
        _require(self.grad_clip > 0.0, "train.grad_clip must be > 0")


@dataclass(frozen=True)
class DataConfig:
    """Skeleton handling: the joint whose ground projection is the root, joints to drop (globs), frame rate."""

    root_joint: str = "Spine2"
    drop: tuple[str, ...] = ("*HandThumb*", "*HandIndex*", "*HandMiddle*", "*HandRing*", "*HandPinky*", "*End")
    fps: int = 30

    def __post_init__(self) -> None:
        _require(bool(self.root_joint), "data.root_joint must not be empty")
        _require(self.fps >= 1, "data.fps must be >= 1")


@dataclass(frozen=True)
class ModelConfig:
    """Everything that defines one model and how it is trained, grouped by part."""

    name: str = "unnamed"
    speech_encoder: SpeechEncoderConfig = field(default_factory=SpeechEncoderConfig)
    style_encoder: StyleEncoderConfig = field(default_factory=StyleEncoderConfig)
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    data: DataConfig = field(default_factory=DataConfig)

    def __post_init__(self) -> None:
        _require(
            not self.loss.choice_prior_kl
            or (self.generator.choice_dim > 0 and self.generator.choice_prior_channels > 0),
            "loss.choice_prior_kl needs a learned choice prior (generator.choice_dim and choice_prior_channels > 0)",
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict of str/int/float/list values (what a weights-only checkpoint can hold)."""
        return _plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ModelConfig:
        """Rebuild a config from `to_dict()` output; unknown keys or wrong types raise GesturecastError."""
        return _build(cls, data, "")


def _plain(value: Any) -> Any:
    """Tuples become lists, recursively, so the dict round-trips through TOML/JSON/torch.save."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (tuple, list)):
        return [_plain(item) for item in value]
    return value


def _convert(value: Any, kind: Any, where: str) -> Any:
    """Check one leaf value against its field type (int, float, str, bool, tuple[str, ...]) and convert it."""
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if kind in (int, str, bool) and type(value) is kind:
        return value
    if kind == tuple[str, ...] and isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
        return tuple(value)
    expected = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(
        kind, "a list of strings"
    )
    raise GesturecastError(f"'{where}' must be {expected}, got {value!r}")


def _build(cls: type, data: Mapping[str, Any], prefix: str) -> Any:
    """Instantiate dataclass `cls` from a mapping, recursing into nested dataclasses; reject unknown keys."""
    if not isinstance(data, Mapping):
        raise GesturecastError(f"'{prefix.rstrip('.') or 'config'}' must be a table")
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise GesturecastError(f"unknown key '{prefix}{key}'")
    values = {}
    for key, value in data.items():
        kind = hints[key]
        if dataclasses.is_dataclass(kind):
            values[key] = _build(kind, value, f"{prefix}{key}.")
        else:
            values[key] = _convert(value, kind, f"{prefix}{key}")
    return cls(**values)


def _key_line(text: str, dotted: str) -> int | None:
    """Line number (1-based) where the dotted key `table.key` is set in TOML `text`, if it can be found."""
    *tables, key = dotted.split(".")
    table = ".".join(tables)
    current = ""
    for number, line in enumerate(text.splitlines(), start=1):
        header = re.match(r"\s*\[\s*([^\]]+?)\s*\]", line)
        if header:
            current = header.group(1)
            if current == dotted:
                return number
        elif current == table and re.match(rf"\s*[\"']?{re.escape(key)}[\"']?\s*=", line):
            return number
    return None


def _merged(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """`base` with `changes` applied: tables merge key by key, recursively; any other value replaces the base's."""
    merged = dict(base)
    for key, value in changes.items():
        inherited = merged.get(key)
        both_tables = isinstance(value, Mapping) and isinstance(inherited, Mapping)
        merged[key] = _merged(inherited, value) if both_tables else value
    return merged


def _is_name(text: str) -> bool:
    """Whether `text` is a bare config name (as opposed to a path)."""
    return re.fullmatch(r"[A-Za-z0-9_-]+", text) is not None


def _shipped_text(name: str) -> tuple[str, str] | None:
    """Where a shipped config lives and its text, or None when no config of that name ships."""
    resource = files(CONFIG_PACKAGE) / f"{name}.toml"
    return (str(resource), resource.read_text(encoding="utf-8")) if resource.is_file() else None


def _base(value: Any, where: str | Path, text: str, chain: tuple[str, ...]) -> ModelConfig:
    """The config that `extends = value` in the file `where` (whose text is `text`) names, loaded with its own bases;
    `chain` holds the real paths of the files above it, so a cycle is reported instead of recursing for ever."""
    line = _key_line(text, EXTENDS_KEY)
    if not isinstance(value, str) or not value:
        raise InputFileError(where, f"'{EXTENDS_KEY}' must be the name or path of a config, got {value!r}", line)
    if _is_name(value):
        shipped = _shipped_text(value)
        if shipped is None:
            raise InputFileError(
                where, f"'{EXTENDS_KEY}' names no config '{value}' (shipped: {', '.join(shipped_configs())})", line
            )
        base_where, base_text = shipped
    else:
        base_path = Path(where).parent / value
        if not base_path.is_file():
            raise InputFileError(where, f"'{EXTENDS_KEY}': no such file {base_path}", line)
        base_where, base_text = str(base_path), read_toml_text(base_path)
    identity = os.path.realpath(base_where)
    if identity in chain:
        cycle = " -> ".join(Path(step).name for step in chain + (identity,))
        raise InputFileError(where, f"'{EXTENDS_KEY}' makes a cycle: {cycle}", line)
    return _parse(base_text, base_where, chain + (identity,))


def _parse(text: str, path: str | Path, chain: tuple[str, ...]) -> ModelConfig:
    """`parse_config` below the files of `chain` (see `_base`)."""
    data = parse_toml(text, path)
    if EXTENDS_KEY in data:
        inherited = _base(data.pop(EXTENDS_KEY), path, text, chain).to_dict()
        del inherited["name"]
        data = _merged(inherited, data)
    data.setdefault("name", Path(path).stem)
    try:
        return ModelConfig.from_dict(data)
    except GesturecastError as error:
        key = re.search(r"'([\w.]+)'", str(error))
        line = _key_line(text, key.group(1)) if key else None
        raise InputFileError(path, str(error), line=line) from None


def parse_config(text: str, path: str | Path) -> ModelConfig:
    """Parse TOML `text` (read from `path`, named in errors; a relative `extends` is found from its folder)."""
    return _parse(text, path, (os.path.realpath(path),))


def shipped_configs() -> list[str]:
    """Names of the model configs that ship with the package (usable as bare names in load_config)."""
    names = [entry.name[:-5] for entry in files(CONFIG_PACKAGE).iterdir() if entry.name.endswith(".toml")]
    return sorted(set(names))


def load_config(path_or_name: str | Path) -> ModelConfig:
    """Load a model config from a TOML path, or a bare name ("paper", "small", "default") shipped in the package."""
    text = str(path_or_name)
    if isinstance(path_or_name, str) and _is_name(text) and not Path(text).is_file():
        shipped = _shipped_text(text)
        if shipped is None:
            raise GesturecastError(f"no config named '{text}' (shipped: {', '.join(shipped_configs())})")
        return parse_config(shipped[1], shipped[0])
    return parse_config(read_toml_text(path_or_name), Path(path_or_name))
