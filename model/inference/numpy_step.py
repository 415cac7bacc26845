"""The live model in numpy, without torch: the frame step (speech encoder + generator), FiLM and the choice prior,
on a checkpoint's weights as `load_checkpoint` gives them (numpy arrays).

A stream on the default fp32 backend steps this, so `gesturecast stream` never imports torch (most of a launch:
docs/performance.md). It is `GestureModel.step`, `init_state`, `restyle` and `choice_prior_of` (model/nets/
networks.py, choices.py) gate for gate: both causal convolutions on the same mirrored ring buffers, ELU, the output
Linear, the FiLM-modulated GRU cells; tests/model/inference/test_numpy_step.py holds the two to float32 rounding.
The weights are stored transposed, (in, out): on the AMD CPUs measured OpenBLAS multiplies a vector by such a matrix
faster than torch's MKL does by the (out, in) one, and numpy's element-wise calls cost less than torch's per-op
dispatch (`gesturecast bench`, variant "numpy"). Its state is a GestureState of numpy arrays (model/nets/states.py),
so everything that batches, holds or drops state rows works on it as on the torch model's.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.nets.config import ModelConfig
from gesturecast.model.nets.states import ConvState, GeneratorState, GestureState, SpeechState

# numpy's OpenBLAS multiplies a few rows by a large matrix through its general product, which first copies the
# whole matrix, so two rows cost several times two matrix-vector products (docs/performance.md has the timings):
# from 2^19 weights and up to 8 rows the row products win, below 2^19 the general product does.
ROWWISE_MIN_WEIGHTS = 1 << 19
ROWWISE_MAX_ROWS = 8


def product(x: np.ndarray, weight_t: np.ndarray) -> np.ndarray:
    """x (B, in) @ weight_t (in, out), as one matrix-vector product per row where that is faster (see above)."""
    rows = x.shape[0]
    if rows == 1 or rows > ROWWISE_MAX_ROWS or weight_t.size < ROWWISE_MIN_WEIGHTS:
        return x @ weight_t
    out = np.empty((rows, weight_t.shape[1]), dtype=np.result_type(x, weight_t))
    for row in range(rows):
        np.matmul(x[row], weight_t, out=out[row])
    return out


def elu(x: np.ndarray) -> np.ndarray:
    """F.elu with alpha 1."""
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def _sigmoid(x: np.ndarray) -> np.ndarray:
    """The logistic function, as tanh (one transcendental call, no overflow for large |x|)."""
    return 0.5 + 0.5 * np.tanh(0.5 * x)


def gru_cell(gates_x: np.ndarray, gates_h: np.ndarray, h: np.ndarray) -> np.ndarray:
    """torch's GRU update h' = (1 - z) n + z h from the input's and the hidden's gate pre-activations (B, 3H), in its
    r, z, n order, and the hidden h (B, H)."""
    size = h.shape[-1]
    reset_update = _sigmoid(gates_x[:, : 2 * size] + gates_h[:, : 2 * size])
    new = np.tanh(gates_x[:, 2 * size :] + reset_update[:, :size] * gates_h[:, 2 * size :])
    return new + reset_update[:, size:] * (h - new)


def batch_rows(x: np.ndarray, batch: int, dim: int, what: str) -> np.ndarray:
    """`x` of shape (dim,) or (batch, dim) as a new float32 (batch, dim) array; anything else is a GesturecastError."""
    x = np.asarray(x, dtype=np.float32)
    if x.shape[-1:] != (dim,) or x.ndim not in (1, 2) or (x.ndim == 2 and x.shape[0] != batch):
        raise GesturecastError(f"{what} must have shape ({dim},) or ({batch}, {dim}), got {tuple(x.shape)}")
    return np.array(np.broadcast_to(x, (batch, dim)))


class CheckedWeights:
    """A checkpoint's weights, handed out as contiguous float32 arrays after their shapes are checked against the
    config (a clear error names the first that does not fit)."""

    def __init__(self, weights: Mapping[str, np.ndarray], config_name: str) -> None:
        self._weights, self._config = weights, config_name

    def take(self, name: str, *shape: int, transpose: bool = False) -> np.ndarray:
        """Weight `name` of `shape`, transposed when asked (the (in, out) layout the products use)."""
        value = self._weights.get(name)
        found = getattr(value, "shape", None)
        if found != shape:
            have = "missing" if value is None else f"{list(found) if found is not None else type(value).__name__}"
            raise GesturecastError(
                f"weights do not fit its config '{self._config}' (saved by another config?): "
                f"{name} is {have} in the file, {list(shape)} for the config"
            )
        array = np.asarray(value, dtype=np.float32)
        return np.ascontiguousarray(array.reshape(shape[0], -1).T if transpose else array)


class NumpyConv:
    """CausalConv1d.step in numpy: the same mirrored ring buffer (ConvState, updated in place), one product."""

    def __init__(self, weights: CheckedWeights, prefix: str, in_channels: int, out_channels: int, kernel: int) -> None:
        self.in_channels, self.kernel_size = in_channels, kernel
        self.weight_t = weights.take(f"{prefix}.conv.weight", out_channels, in_channels, kernel, transpose=True)
        self.bias = weights.take(f"{prefix}.conv.bias", out_channels)

    def init_state(self, batch: int) -> ConvState:
        """A stream that has seen only zeros (the zeros the sequence forward pads with)."""
        return ConvState(buffer=np.zeros((batch, self.in_channels, 2 * self.kernel_size), np.float32), pos=0)

    def step(self, x: np.ndarray, state: ConvState) -> np.ndarray:
        """(B, C_in) -> (B, C_out), advancing the ring."""
        k, p, ring = self.kernel_size, state.pos, state.buffer
        ring[:, :, p] = x
        ring[:, :, p + k] = x
        state.pos = (p + 1) % k
        return product(ring[:, :, p + 1 : p + 1 + k].reshape(x.shape[0], -1), self.weight_t) + self.bias


class NumpyStepModel:
    """The live half of GestureModel in numpy (see the module doc): init_state, restyle and step on numpy arrays,
    and the choice latent's prior for a style."""

    def __init__(self, weights: Mapping[str, np.ndarray], config: ModelConfig, pose_dim: int) -> None:
        checked = CheckedWeights(weights, config.name)
        take = checked.take
        s, g = config.speech_encoder, config.generator
        self.in_dim, self.pose_dim, self.gru_size = s.in_dim, pose_dim, g.gru_size
        self.latent_dim, self.choice_dim = config.style_encoder.latent_dim, g.choice_dim
        self.cond_dim = self.latent_dim + self.choice_dim
        self.convs = (
            NumpyConv(checked, "speech_encoder.conv_1", s.in_dim, s.channels, s.kernel_1),
            NumpyConv(checked, "speech_encoder.conv_2", s.channels, s.channels, s.kernel_2),
        )
        self.speech_out = (
            take("speech_encoder.out.weight", s.out_dim, s.channels, transpose=True),
            take("speech_encoder.out.bias", s.out_dim),
        )
        sizes = [s.out_dim + pose_dim] + [g.gru_size] * (g.layers - 1)
        gates = 3 * g.gru_size
        self.cells = [
            (
                take(f"generator.cells.{i}.weight_ih", gates, size, transpose=True),
                take(f"generator.cells.{i}.weight_hh", gates, g.gru_size, transpose=True),
                take(f"generator.cells.{i}.bias_ih", gates),
                take(f"generator.cells.{i}.bias_hh", gates),
            )
            for i, size in enumerate(sizes)
        ]
        # every layer's FiLM (cond_dim, layers * 2H) in one product: gamma then beta of layer 0, then layer 1's
        self.film = (
            np.concatenate(
                [
                    take(f"generator.film.{i}.weight", 2 * g.gru_size, self.cond_dim, transpose=True)
                    for i in range(g.layers)
                ],
                axis=1,
            ),
            np.concatenate([take(f"generator.film.{i}.bias", 2 * g.gru_size) for i in range(g.layers)]),
        )
        self.pose_out = (
            take("generator.out.weight", pose_dim, g.gru_size, transpose=True),
            take("generator.out.bias", pose_dim),
        )
        self.prior = None
        if g.choice_dim > 0 and g.choice_prior_channels > 0:
            channels = g.choice_prior_channels
            self.prior = (
                take("choice_prior.hidden.weight", channels, self.latent_dim, transpose=True),
                take("choice_prior.hidden.bias", channels),
                take("choice_prior.head.weight", 2 * g.choice_dim, channels, transpose=True),
                take("choice_prior.head.bias", 2 * g.choice_dim),
            )

    def condition(self, style: np.ndarray) -> np.ndarray:
        """The FiLM input (..., cond_dim): a style embedding (..., latent) with the choice latent's prior mean (zeros)
        appended, or a full condition as it is (GestureGenerator.condition)."""
        style = np.asarray(style, dtype=np.float32)
        if style.shape[-1] == self.cond_dim:
            return style
        if style.shape[-1] != self.latent_dim:
            raise GesturecastError(
                f"style embedding must have {self.latent_dim} values (or {self.cond_dim} with the choice latent), "
                f"got {style.shape[-1]}"
            )
        return np.concatenate([style, np.zeros((*style.shape[:-1], self.choice_dim), np.float32)], axis=-1)

    def film_params(self, condition: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Condition (B, cond_dim) -> (gamma, beta), each (layers, B, H), as GestureGenerator.film_params."""
        batch, layers = condition.shape[0], len(self.cells)
        films = (product(condition, self.film[0]) + self.film[1]).reshape(batch, layers, 2, self.gru_size)
        films = films.transpose(2, 1, 0, 3)  # (gamma or beta, layer, B, H)
        return np.ascontiguousarray(films[0]), np.ascontiguousarray(films[1])

    def choice_prior_of(self, style: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation (..., choice_dim) of the choice latent's prior for style embeddings
        (..., latent), as GestureModel.choice_prior_of: the learned prior's, else N(0, I)'s."""
        style = np.asarray(style, dtype=np.float32)
        if self.prior is None:
            zeros = np.zeros((*style.shape[:-1], self.choice_dim), np.float32)
            return zeros, zeros + 1.0
        hidden_t, hidden_b, head_t, head_b = self.prior
        out = elu(style @ hidden_t + hidden_b) @ head_t + head_b
        return out[..., : self.choice_dim], np.exp(0.5 * out[..., self.choice_dim :])

    def init_state(self, batch: int, style_embedding: np.ndarray, y0: np.ndarray) -> GestureState:
        """State of `batch` streams that heard nothing, FiLM cached from the style (or condition), y_{-1} = y0."""
        gamma, beta = self.film_params(
            batch_rows(self.condition(style_embedding), batch, self.cond_dim, "style condition")
        )
        return GestureState(
            speech=SpeechState(conv_1=self.convs[0].init_state(batch), conv_2=self.convs[1].init_state(batch)),
            generator=GeneratorState(
                hidden=np.zeros((len(self.cells), batch, self.gru_size), np.float32),
                prev=batch_rows(y0, batch, self.pose_dim, "initial pose features"),
                gamma=gamma,
                beta=beta,
            ),
        )

    def restyle(self, state: GestureState, style_embedding: np.ndarray) -> GestureState:
        """Replace the cached FiLM with that of a new style or condition (B, ·) or (·,), keeping the motion state."""
        batch = state.generator.prev.shape[0]
        condition = batch_rows(self.condition(style_embedding), batch, self.cond_dim, "style condition")
        state.generator.gamma, state.generator.beta = self.film_params(condition)
        return state

    def speech_step(self, frame: np.ndarray, state: GestureState) -> np.ndarray:
        """SpeechEncoder.step: audio features (B, in_dim) -> speech embedding (B, out_dim)."""
        hidden = elu(self.convs[0].step(frame, state.speech.conv_1))
        hidden = elu(self.convs[1].step(hidden, state.speech.conv_2))
        return product(hidden, self.speech_out[0]) + self.speech_out[1]

    def cell(self, layer: int, x: np.ndarray, h: np.ndarray) -> np.ndarray:
        """The GRU update of generator layer `layer` for its input x (B, in) and hidden h (B, H)."""
        weight_ih_t, weight_hh_t, bias_ih, bias_hh = self.cells[layer]
        return gru_cell(product(x, weight_ih_t) + bias_ih, product(h, weight_hh_t) + bias_hh, h)

    def output(self, x: np.ndarray) -> np.ndarray:
        """The generator's output Linear: the last layer's modulated hidden (B, H) -> y_t (B, D)."""
        return product(x, self.pose_out[0]) + self.pose_out[1]

    def generator_step(self, speech: np.ndarray, state: GeneratorState) -> np.ndarray:
        """GestureGenerator.step: speech embedding (B, S) -> y_t (B, D); new hiddens and y_t go into `state`. The
        layers' updates and the output are `cell` and `output` (the int8 step's are torch's int8 kernels)."""
        gamma, beta, hidden = state.gamma, state.beta, state.hidden
        x = np.concatenate([speech, state.prev], axis=-1)
        new_hidden = np.empty_like(hidden)
        for layer in range(len(hidden)):
            new_hidden[layer] = self.cell(layer, x, hidden[layer])
            x = (1.0 + gamma[layer]) * new_hidden[layer] + beta[layer]
        y = self.output(x)
        state.hidden, state.prev = new_hidden, y
        return y

    def step(self, audio_frame: np.ndarray, state: GestureState) -> tuple[np.ndarray, GestureState]:
        """One audio feature frame (B, in_dim) -> pose features y_t (B, D), as GestureModel.step."""
        speech = self.speech_step(np.asarray(audio_frame, dtype=np.float32), state)
        return self.generator_step(speech, state.generator), state
