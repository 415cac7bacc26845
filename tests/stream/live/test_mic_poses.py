"""The microphone path end to end (no sound card here, so the real MicSource callback is driven by the
stand-in InputStream of test_sources.py, fed from a WAV at 48 kHz in 480-sample blocks): the poses it
yields match the 16 kHz WAV path within the resampler's tolerance."""

from __future__ import annotations

import numpy as np

from gesturecast.model.features.audio_io import resample
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.sources import MicSource
from gesturecast.stream.live.streaming_generator import StreamingGenerator
from helpers.fake_microphone import SR, FakeDevice, read_until, speech_clip


def test_mic_at_48k_gives_the_wav_paths_poses(data_dir, trained_run):
    model = PretrainedModel.load(trained_run / "model.pt")
    ref = speech_clip(data_dir, 3.0)
    device = FakeDevice(resample(ref, SR, 48000).astype(np.float32), 48000)  # paced at real time
    assert device.block == 480
    with MicSource(None, stream_factory=device.factory, samplerate=48000) as mic:
        blocks = [b for b, _ in read_until(mic, len(ref) - 400)]
    live = StreamingGenerator(model, next(iter(model.styles)), root_mode="free")
    mic_poses = [p for b in blocks for p in live.push(b.samples)]
    offline = StreamingGenerator(model, next(iter(model.styles)), root_mode="free")
    wav_poses = offline.push(ref)
    n = min(len(mic_poses), len(wav_poses))
    assert n >= 85  # ≈ 3 s of poses
    mic_pos = np.stack([p.world_positions for p in mic_poses[:n]])
    wav_pos = np.stack([p.world_positions for p in wav_poses[:n]])
    error_cm = np.linalg.norm(mic_pos - wav_pos, axis=-1)
    # soxr HQ 16k -> 48k -> 16k is not bit-exact, so features (and poses) differ slightly
    assert error_cm.mean() < 0.5 and error_cm.max() < 3.0, (error_cm.mean(), error_cm.max())
    assert [p.index for p in mic_poses[:n]] == list(range(n))
