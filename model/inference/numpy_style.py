"""The style encoder in numpy, without torch: a BVH exemplar's normalised motion -> (mu, logvar), as
`StyleEncoder.forward` in eval mode (model/nets/networks.py), so `--style CLIP.bvh` and a style folder need no torch.

2 x [Conv1d (same padding) -> ReLU -> LayerNorm over channels] -> bidirectional GRU -> mean over time -> Linear;
dropout is the identity at inference. tests/model/inference/test_numpy_style.py holds it to torch's to float32
rounding. It runs once per clip, not per frame.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.inference.numpy_step import CheckedWeights, gru_cell
from gesturecast.model.nets.config import ModelConfig

#: nn.LayerNorm's default epsilon.
LAYER_NORM_EPS = 1e-5


def same_conv(x: np.ndarray, weight_t: np.ndarray, bias: np.ndarray, kernel: int) -> np.ndarray:
    """nn.Conv1d with an odd `kernel` and same padding over a clip (M, C_in) -> (M, C_out), for weights taken
    transposed ((C_in * kernel, C_out))."""
    pad = kernel // 2
    padded = np.pad(x, ((pad, pad), (0, 0)))
    windows = np.lib.stride_tricks.sliding_window_view(padded, kernel, axis=0)  # (M, C_in, k)
    return windows.reshape(x.shape[0], -1) @ weight_t + bias


class NumpyStyleEncoder:
    """StyleEncoder's eval forward on a checkpoint's weights (numpy arrays, shapes checked against the config)."""

    def __init__(self, weights: Mapping[str, np.ndarray], config: ModelConfig, pose_dim: int) -> None:
        take = CheckedWeights(weights, config.name).take
        s = config.style_encoder
        self.pose_dim, self.kernel, self.latent_dim = pose_dim, s.kernel, s.latent_dim
        self.blocks = [
            (
                take(f"style_encoder.conv_{i}.weight", s.conv_channels, channels_in, s.kernel, transpose=True),
                take(f"style_encoder.conv_{i}.bias", s.conv_channels),
                take(f"style_encoder.norm_{i}.weight", s.conv_channels),
                take(f"style_encoder.norm_{i}.bias", s.conv_channels),
            )
            for i, channels_in in ((1, pose_dim), (2, s.conv_channels))
        ]
        gates = 3 * s.gru_size
        self.directions = [
            (
                take(f"style_encoder.gru.weight_ih_l0{suffix}", gates, s.conv_channels, transpose=True),
                take(f"style_encoder.gru.weight_hh_l0{suffix}", gates, s.gru_size, transpose=True),
                take(f"style_encoder.gru.bias_ih_l0{suffix}", gates),
                take(f"style_encoder.gru.bias_hh_l0{suffix}", gates),
            )
            for suffix in ("", "_reverse")
        ]
        self.head = (
            take("style_encoder.head.weight", 2 * s.latent_dim, 2 * s.gru_size, transpose=True),
            take("style_encoder.head.bias", 2 * s.latent_dim),
        )

    def _block(
        self, x: np.ndarray, weight_t: np.ndarray, bias: np.ndarray, scale: np.ndarray, shift: np.ndarray
    ) -> np.ndarray:
        """(M, C_in) -> (M, C_out): Conv1d with same padding -> ReLU -> LayerNorm over channels."""
        out = np.maximum(same_conv(x, weight_t, bias, self.kernel), 0.0)
        mean = out.mean(axis=-1, keepdims=True)
        var = ((out - mean) ** 2).mean(axis=-1, keepdims=True)
        return (out - mean) / np.sqrt(var + LAYER_NORM_EPS) * scale + shift

    def _gru(self, x: np.ndarray, direction: int) -> np.ndarray:
        """One direction of the GRU over the clip (M, C) -> its outputs (M, H), in the clip's time order."""
        weight_ih_t, weight_hh_t, bias_ih, bias_hh = self.directions[direction]
        gates_x = x @ weight_ih_t + bias_ih
        h = np.zeros((1, weight_hh_t.shape[0]), np.float32)
        out = np.empty((x.shape[0], h.shape[1]), np.float32)
        order = range(x.shape[0]) if direction == 0 else range(x.shape[0] - 1, -1, -1)
        for t in order:
            h = gru_cell(gates_x[t : t + 1], h @ weight_hh_t + bias_hh, h)
            out[t] = h[0]
        return out

    def encode(self, clip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised motion features (M, pose_dim) -> (mu, logvar), each (latent,) float32."""
        clip = np.asarray(clip, dtype=np.float32)
        if clip.ndim != 2 or clip.shape[1] != self.pose_dim or clip.shape[0] < 1:
            raise GesturecastError(
                f"style clip features must have shape (frames>=1, {self.pose_dim}), got {tuple(clip.shape)}"
            )
        hidden = self._block(self._block(clip, *self.blocks[0]), *self.blocks[1])
        outputs = np.concatenate([self._gru(hidden, 0), self._gru(hidden, 1)], axis=-1)
        summary = outputs.mean(axis=0) @ self.head[0] + self.head[1]
        return summary[: self.latent_dim].copy(), summary[self.latent_dim :].copy()
