"""Audio sources: MicSource through a stand-in InputStream, WavSource pacing/looping, device listing.

This machine has no sound card, so the microphone path is driven by `FakeInputStream`, a stand-in for
sounddevice.InputStream that runs MicSource's real callback from its own thread, with PortAudio-like
time_info and CallbackFlags-like status objects; only the test marked for real devices needs one.
"""

from __future__ import annotations

import importlib.abc
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.features.audio_io import load_audio, resample
from gesturecast.stream.live import devices
from gesturecast.stream.live.capture import CaptureRing, StreamClock
from gesturecast.stream.live.sources import AudioBlock, MicSource, WavSource
from helpers.fake_microphone import SR, FakeDevice, read_until, speech_clip


def _best_lag_corr(out: np.ndarray, ref: np.ndarray, max_lag: int = 20) -> tuple[int, float]:
    """The lag (out[i + lag] ~ ref[i]) with the highest correlation, and that correlation."""
    n = min(len(out), len(ref)) - 2 * max_lag
    best = max(
        (
            (lag, float(np.corrcoef(out[max_lag + lag : max_lag + lag + n], ref[max_lag : max_lag + n])[0, 1]))
            for lag in range(-max_lag, max_lag + 1)
        ),
        key=lambda lc: lc[1],
    )
    return best


def _contiguous(blocks: list[AudioBlock]) -> bool:
    return all(b.start_sample == a.end_sample for a, b in zip(blocks, blocks[1:])) and blocks[0].start_sample == 0


@pytest.mark.parametrize("rate, zero_adc", [(48000, False), (44100, True)])
def test_mic_matches_file_and_stamps_capture_times(data_dir: Path, rate: int, zero_adc: bool) -> None:
    ref = speech_clip(data_dir, 1.2)
    device = FakeDevice(resample(ref, SR, rate).astype(np.float32), rate, zero_adc=zero_adc)
    with MicSource(None, stream_factory=device.factory, samplerate=rate) as mic:
        assert mic.sample_rate == SR and mic.input_rate == rate
        got = read_until(mic, len(ref) - 400)
    blocks = [b for b, _ in got]
    out = np.concatenate([b.samples for b in blocks])
    assert out.dtype == np.float32 and _contiguous(blocks)
    lag, corr = _best_lag_corr(out, ref[: len(out)])
    assert abs(lag) <= 1 and corr > 0.999, (lag, corr)
    arrivals = np.array([b.arrival_time for b in blocks])
    assert np.all(np.diff(arrivals) >= 0)
    returned = np.array([t for _, t in got])
    assert np.all(arrivals <= returned) and np.all(returned - arrivals < 0.2)
    # The last sample of each block was captured by the stand-in at t_capture0 + end / 16 kHz.
    expected = device.t_capture0 + np.array([b.end_sample for b in blocks]) / SR
    tolerance = 0.03 if zero_adc else 0.002
    assert np.abs(arrivals - expected).max() < tolerance
    assert mic.overflows == 0


def test_mic_counts_overflow_and_keeps_the_sample_clock(data_dir: Path) -> None:
    ref = speech_clip(data_dir, 1.2, pad=0.0)
    rate = 48000
    device = FakeDevice(
        resample(ref, SR, rate).astype(np.float32),
        rate,
        speed=np.inf,
        gate_at=int(0.8 * rate),
        overflow_blocks=frozenset({3}),
    )
    with MicSource(None, ring_seconds=0.5, stream_factory=device.factory, samplerate=rate, stall_seconds=10) as mic:
        assert device.reached_gate.wait(5.0)
        # The consumer stalled while 0.8 s arrived: the 0.5 s ring kept the first 0.5 s, 0.3 s was dropped.
        assert mic.dropped_samples == int(0.3 * rate)
        assert mic.overflows == int(0.3 * rate) // 480 + 1
        first = read_until(mic, int(0.45 * SR))
        device.gate.set()
        assert device.finished.wait(5.0)
        rest = read_until(mic, len(ref) - 400 - sum(len(b.samples) for b, _ in first))
    blocks = [b for b, _ in first + rest]
    out = np.concatenate([b.samples for b in blocks])
    assert _contiguous(blocks) and np.all(np.diff([b.arrival_time for b in blocks]) >= 0)
    # Lost audio comes back as silence, so everything after the gap sits at its true position.
    kept, lost = slice(0, int(0.49 * SR)), slice(int(0.51 * SR), int(0.79 * SR))
    after = slice(int(0.81 * SR), len(out))
    assert np.corrcoef(out[kept], ref[kept])[0, 1] > 0.999
    assert np.abs(out[lost]).max() < 1e-3
    assert np.corrcoef(out[after], ref[after])[0, 1] > 0.999


@pytest.mark.parametrize("fault", ["inactive", "error", "hang"])
def test_mic_reports_a_dead_stream_and_recovers(data_dir: Path, fault: str) -> None:
    ref = speech_clip(data_dir, 1.0)
    rate = 48000
    device = FakeDevice(
        resample(ref, SR, rate).astype(np.float32), rate, speed=2.0, fault_at=int(0.4 * rate), fault=fault, outage=0.35
    )
    messages: list[str] = []
    with MicSource(
        None,
        stream_factory=device.factory,
        samplerate=rate,
        retry_seconds=0.1,
        stall_seconds=0.15,
        on_status=messages.append,
    ) as mic:
        got = read_until(mic, int(0.9 * SR), limit_s=8.0)
        assert mic.restarts == 1 and mic.running
    assert len(messages) == 2, messages
    assert "stopped" in messages[0] and "retrying every 0.1 s" in messages[0]
    assert {"inactive": "stream stopped", "error": "PortAudio error", "hang": "no audio callback"}[fault] in messages[0]
    assert "is back" in messages[1]
    assert device.opened == 2 and device.failed_opens >= 1
    blocks = [b for b, _ in got]
    assert _contiguous(blocks) and np.all(np.diff([b.arrival_time for b in blocks]) >= 0)
    # Reads continued after the outage with the audio the device delivered once it came back.
    assert sum(len(b.samples) for b in blocks) >= int(0.9 * SR)


def test_mic_open_failure_is_a_clear_error() -> None:
    device = FakeDevice(np.zeros(4800, np.float32), 48000, available=False)
    with pytest.raises(GesturecastError, match="cannot open microphone 'usb': device unplugged"):
        MicSource("usb", stream_factory=device.factory, samplerate=48000)
    with pytest.raises(GesturecastError, match="explicit samplerate"):
        MicSource(None, stream_factory=device.factory)


def test_capture_ring_mixes_channels_and_drops_when_full() -> None:
    ring = CaptureRing(frames=10, chunks=8)
    stereo = np.stack([np.arange(6, dtype=np.float32), np.arange(6, dtype=np.float32) + 2], axis=1)
    assert ring.push(stereo, 1.0)
    assert not ring.push(stereo, 2.0)  # 6 + 6 > 10 frames
    assert ring.overflows == 1 and ring.dropped_frames == 6
    (chunk,) = ring.pop()
    np.testing.assert_array_equal(chunk.samples, np.arange(6) + 1.0)
    assert ring.push(stereo[:, :1], 3.0) and ring.push(stereo[:4, :1], 4.0)  # wraps around the end
    a, b = ring.pop()
    assert (a.gap, a.capture_time, b.gap) == (6, 3.0, 0)
    np.testing.assert_array_equal(np.concatenate([a.samples, b.samples]), np.r_[0:6, 0:4])


def test_stream_clock_maps_stamps_to_monotonic_time() -> None:
    clock = StreamClock()
    # Stream clock = monotonic + 4900; the second callback ran 5 ms late, which must not leak into its stamp.
    assert clock.capture_time(100.0, 5000.0 - 0.012, 5000.0, 480, 48000) == pytest.approx(100.0 - 0.012)
    assert clock.capture_time(100.015, 5000.0, 5000.01, 480, 48000) == pytest.approx(100.0, abs=1e-4)
    assert clock.capture_time(100.0, 0.0, 5000.0, 480, 48000) == pytest.approx(100.0 - 0.01)  # no stamps
    assert clock.capture_time(100.0, 4000.0, 5000.0, 480, 48000) == pytest.approx(100.0 - 0.01)  # bogus stamp


def test_importing_sources_does_not_import_sounddevice() -> None:
    code = "import sys, gesturecast.stream.live.sources; assert 'sounddevice' not in sys.modules, 'imported'"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


class _NoPortAudio(importlib.abc.MetaPathFinder):
    """Makes `import sounddevice` fail the way it does when libportaudio is missing."""

    def find_spec(self, name: str, path: object, target: object = None) -> None:
        if name == "sounddevice":
            raise OSError("PortAudio library not found")
        return None


def test_missing_portaudio_is_one_clear_message(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delitem(sys.modules, "sounddevice", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_NoPortAudio(), *sys.meta_path])
    with pytest.raises(GesturecastError, match="^PortAudio not found: apt-get install libportaudio2$"):
        devices.load_sounddevice()
    assert devices.format_devices() == (devices.PORTAUDIO_MISSING, False)
    with pytest.raises(GesturecastError, match="PortAudio not found"):
        MicSource(None)


FAKE_DEVICES = [
    {
        "index": 0,
        "name": "HDA Intel PCH: ALC3246 Analog (hw:0,0)",
        "channels": 2,
        "default_samplerate": 44100.0,
        "hostapi": "ALSA",
        "is_default": False,
    },
    {
        "index": 3,
        "name": "USB Audio Mic",
        "channels": 1,
        "default_samplerate": 48000.0,
        "hostapi": "ALSA",
        "is_default": True,
    },
    {
        "index": 4,
        "name": "USB Audio Mic (monitor)",
        "channels": 1,
        "default_samplerate": 48000.0,
        "hostapi": "ALSA",
        "is_default": False,
    },
]


def test_match_input_device_by_index_name_and_default() -> None:
    assert devices.match_input_device(FAKE_DEVICES, None)["index"] == 3
    assert devices.match_input_device(FAKE_DEVICES, 4)["index"] == 4
    assert devices.match_input_device(FAKE_DEVICES, "0")["index"] == 0
    assert devices.match_input_device(FAKE_DEVICES, "alc3246")["index"] == 0
    assert devices.match_input_device(FAKE_DEVICES, "usb audio mic")["index"] == 3  # exact name wins
    with pytest.raises(GesturecastError, match="several input devices") as err:
        devices.match_input_device(FAKE_DEVICES, "usb")
    assert "USB Audio Mic (monitor)" in str(err.value)
    with pytest.raises(GesturecastError, match="no audio input device matches 'webcam'") as err:
        devices.match_input_device(FAKE_DEVICES, "webcam")
    assert "ALC3246" in str(err.value) and "48000 Hz" in str(err.value)
    with pytest.raises(GesturecastError, match="index 7"):
        devices.match_input_device(FAKE_DEVICES, 7)
    with pytest.raises(GesturecastError, match="no audio input devices found"):
        devices.match_input_device([], None)


def _input_devices_or_empty() -> list[dict]:
    try:
        return devices.list_input_devices()
    except GesturecastError:
        return []


def test_device_listing_without_devices_says_so() -> None:
    if _input_devices_or_empty():
        pytest.skip(reason="this machine has audio input devices")
    text, ok = devices.format_devices()
    assert not ok and ("no audio input devices" in text or "PortAudio not found" in text)
    with pytest.raises(GesturecastError, match="no audio input devices|PortAudio not found"):
        MicSource("anything")


@pytest.mark.skipif(not _input_devices_or_empty(), reason="no audio input device on this machine")
def test_real_microphone_delivers_16k_blocks() -> None:
    text, ok = devices.format_devices()
    assert ok and "*" in text
    with MicSource(None) as mic:
        block = mic.read(timeout=3.0)
    assert block is not None and block.samples.dtype == np.float32 and len(block.samples) > 0
    assert block.arrival_time <= time.monotonic()


@pytest.fixture
def short_wav(tmp_path: Path) -> Path:
    """A 0.5 s 48 kHz stereo chirp file (so loading resamples and mixes)."""
    t = np.arange(int(0.5 * 48000)) / 48000
    tone = 0.3 * np.sin(2 * np.pi * (200 + 800 * t) * t)
    path = tmp_path / "chirp.wav"
    sf.write(path, np.stack([tone, 0.5 * tone], axis=1), 48000, subtype="FLOAT")
    return path


def _drain(source: WavSource, limit: int = 100000) -> list[AudioBlock]:
    blocks = []
    while len(blocks) < limit and (block := source.read()) is not None:
        blocks.append(block)
    return blocks


def test_wav_fast_mode_gives_exactly_the_file(data_dir: Path) -> None:
    path = data_dir / "speech" / "arctic_a0009.wav"
    with WavSource(path, realtime=False, block_ms=10) as src:
        blocks = _drain(src)
        assert src.ended and src.read() is None
    np.testing.assert_array_equal(np.concatenate([b.samples for b in blocks]), load_audio(path))
    assert _contiguous(blocks) and all(len(b.samples) == 160 for b in blocks[:-1])


def test_wav_loop_keeps_counting(short_wav: Path) -> None:
    audio = load_audio(short_wav)
    with WavSource(short_wav, realtime=False, loop=True, block_ms=7) as src:
        blocks = _drain(src, limit=int(2.5 * len(audio) / src.block))
        assert not src.ended
    out = np.concatenate([b.samples for b in blocks])
    assert _contiguous(blocks) and blocks[-1].end_sample > 2 * len(audio)
    np.testing.assert_array_equal(out, np.resize(audio, len(out)))


def test_wav_realtime_is_paced_to_absolute_deadlines(short_wav: Path) -> None:
    with WavSource(short_wav, realtime=True) as src:
        start = time.monotonic()
        blocks = _drain(src)
        elapsed = time.monotonic() - start
    assert 0.4 < elapsed < 0.6
    due = np.array([b.arrival_time for b in blocks]) - blocks[0].arrival_time
    np.testing.assert_allclose(due, (np.array([b.end_sample for b in blocks]) - 160) / SR, atol=1e-9)


def test_wav_realtime_read_times_out_without_losing_a_block(short_wav: Path) -> None:
    with WavSource(short_wav, realtime=True, block_ms=100) as src:
        assert src.read(timeout=0.01) is None  # the first block is due 0.1 s after the first read
        block = src.read()
    assert block is not None and block.start_sample == 0 and len(block.samples) == 1600


def test_wav_unknown_file_is_an_input_file_error(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="missing.wav: no such file"):
        WavSource(tmp_path / "missing.wav")
