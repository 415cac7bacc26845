"""Audio input devices: load PortAudio lazily, list and pick microphones, and format `gesturecast devices`.

sounddevice is imported only inside these functions, so the rest of gesturecast (and `--help`)
works on machines without PortAudio; its absence becomes one clear GesturecastError.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

from gesturecast.model.core.errors import GesturecastError

#: The message shown whenever the PortAudio shared library cannot be loaded.
PORTAUDIO_MISSING = "PortAudio not found: apt-get install libportaudio2"


def load_sounddevice() -> ModuleType:
    """Import sounddevice on first use; a missing PortAudio or package becomes a GesturecastError."""
    try:
        return importlib.import_module("sounddevice")
    except OSError:
        raise GesturecastError(PORTAUDIO_MISSING) from None
    except ImportError:
        raise GesturecastError("the sounddevice package is not installed: pip install sounddevice") from None


def rescan() -> None:
    """Make PortAudio re-enumerate devices (so a re-plugged microphone is seen); call with no stream open."""
    sd = load_sounddevice()
    terminate, initialize = getattr(sd, "_terminate", None), getattr(sd, "_initialize", None)
    if terminate is not None and initialize is not None:
        terminate()
        initialize()


def list_input_devices() -> list[dict[str, Any]]:
    """Every device with input channels: index, name, channels, default_samplerate, hostapi, is_default."""
    sd = load_sounddevice()
    hostapis = sd.query_hostapis()
    default_input = sd.default.device[0]
    return [
        {
            "index": int(info["index"]),
            "name": str(info["name"]),
            "channels": int(info["max_input_channels"]),
            "default_samplerate": float(info["default_samplerate"]),
            "hostapi": str(hostapis[info["hostapi"]]["name"]),
            "is_default": int(info["index"]) == default_input,
        }
        for info in sd.query_devices()
        if info["max_input_channels"] > 0
    ]


def describe(devices: list[dict[str, Any]]) -> str:
    """One line per input device, for error messages and the devices table."""
    if not devices:
        return "(no audio input devices)"
    return "\n".join(
        f"{'*' if d['is_default'] else ' '} {d['index']:>3}  {d['name']}  "
        f"({d['channels']} ch, {d['default_samplerate']:g} Hz, {d['hostapi']})"
        for d in devices
    )


def match_input_device(devices: list[dict[str, Any]], wanted: int | str | None) -> dict[str, Any]:
    """Pick one input device: None = the default, an int (or digit string) = its index, else a name substring.

    Names match case-insensitively; an exact name beats substrings; no match or several matches
    raise a GesturecastError that lists the available inputs.
    """
    if not devices:
        raise GesturecastError("no audio input devices found (is a microphone connected?)")
    listing = f"available inputs:\n{describe(devices)}"
    if wanted is None:
        defaults = [d for d in devices if d["is_default"]]
        if not defaults:
            raise GesturecastError(f"no default audio input device; choose one with --device\n{listing}")
        return defaults[0]
    if isinstance(wanted, int) or wanted.strip().isdigit():
        index = int(wanted)
        found = [d for d in devices if d["index"] == index]
        if not found:
            raise GesturecastError(f"no audio input device with index {index}\n{listing}")
        return found[0]
    key = wanted.strip().casefold()
    exact = [d for d in devices if d["name"].casefold() == key]
    found = exact or [d for d in devices if key in d["name"].casefold()]
    if not found:
        raise GesturecastError(f"no audio input device matches {wanted!r}\n{listing}")
    if len(found) > 1:
        raise GesturecastError(f"{wanted!r} matches several input devices, give the index instead:\n{describe(found)}")
    return found[0]


def resolve_input_device(wanted: int | str | None) -> dict[str, Any]:
    """The input device a user asked for, looked up among the devices PortAudio sees now."""
    return match_input_device(list_input_devices(), wanted)


def format_devices() -> tuple[str, bool]:
    """Text for `gesturecast devices` and whether a usable input exists (False: PortAudio absent or no inputs)."""
    try:
        devices = list_input_devices()
    except GesturecastError as exc:
        return str(exc), False
    if not devices:
        return "no audio input devices found (PortAudio sees no device with input channels)", False
    return f"audio input devices (* = default):\n{describe(devices)}", True
