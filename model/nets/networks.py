"""The causal gesture model (Ghorbani, Ferstl, Carbonneau, ICMI 2022, made causal): speech encoder,
variational style encoder, FiLM-conditioned autoregressive GRU generator, and their frame `step`s.

Every sequence `forward` here computes exactly what its `step` computes frame by frame (up to
floating-point summation order), so one set of weights serves training and live streaming.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.nets.choice_noise import choice_path, prior_latent
from gesturecast.model.nets.choices import ChoiceEncoder, ChoicePrior, ChoiceTerms
from gesturecast.model.nets.config import GeneratorConfig, ModelConfig, SpeechEncoderConfig, StyleEncoderConfig
from gesturecast.model.nets.states import ConvState, GeneratorState, GestureState, SpeechState
from gesturecast.model.nets.streaming import StreamingModule, new_zeros


def _rows(x: Tensor, batch: int, dim: int, what: str) -> Tensor:
    """`x` of shape (dim,) or (batch, dim) as (batch, dim); anything else is a GesturecastError."""
    if x.shape[-1:] != (dim,) or x.dim() not in (1, 2) or (x.dim() == 2 and x.shape[0] != batch):
        raise GesturecastError(f"{what} must have shape ({dim},) or ({batch}, {dim}), got {tuple(x.shape)}")
    return x.expand(batch, dim)


def _check_features(x: Tensor, dim: int, what: str) -> None:
    """Require a (B, T, dim) tensor with T >= 1 (a feature dimension that does not match the model is a user
    mistake)."""
    if x.dim() != 3 or x.shape[-1] != dim or x.shape[1] < 1:
        raise GesturecastError(f"{what} must have shape (batch, frames>=1, {dim}), got {tuple(x.shape)}")


class CausalConv1d(StreamingModule[ConvState]):
    """Conv1d with left padding only (output t sees inputs t-k+1..t) and a ring-buffer frame step."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int) -> None:
        super().__init__()
        self.kernel_size = kernel_size
        self.conv = nn.Conv1d(in_channels, out_channels, kernel_size)

    def forward(self, x: Tensor) -> Tensor:
        """(B, C_in, T) -> (B, C_out, T), zeros before the first frame."""
        return self.conv(F.pad(x, (self.kernel_size - 1, 0)))

    def init_state(self, batch: int) -> ConvState:
        """A stream that has seen only zeros (the same zeros the sequence forward pads with)."""
        return ConvState(buffer=new_zeros(self, batch, self.conv.in_channels, 2 * self.kernel_size), pos=0)

    def window(self, x: Tensor, state: ConvState) -> Tensor:
        """Write x (B, C_in) into the ring (two slots, so the last k frames lie side by side) and return those k
        frames as (B, C_in * k), channel-major as the kernel's weight is laid out."""
        k, p = self.kernel_size, state.pos
        state.buffer[:, :, p] = x
        state.buffer[:, :, p + k] = x
        state.pos = (p + 1) % k
        return state.buffer[:, :, p + 1 : p + 1 + k].reshape(x.shape[0], -1)

    def step(self, x: Tensor, state: ConvState) -> tuple[Tensor, ConvState]:
        """(B, C_in) -> (B, C_out): one matmul over the k-frame window."""
        weight = self.conv.weight.reshape(self.conv.out_channels, -1)
        return F.linear(self.window(x, state), weight, self.conv.bias), state


class SpeechEncoder(StreamingModule[SpeechState]):
    """Causal Conv1d(k1) -> ELU -> dropout -> Conv1d(k2) -> ELU -> dropout -> frame-wise Linear (the paper's
    encoder made causal: docs/design.md, "The model")."""

    def __init__(self, cfg: SpeechEncoderConfig) -> None:
        super().__init__()
        self.in_dim = cfg.in_dim
        self.receptive_field = cfg.receptive_field
        self.conv_1 = CausalConv1d(cfg.in_dim, cfg.channels, cfg.kernel_1)
        self.conv_2 = CausalConv1d(cfg.channels, cfg.channels, cfg.kernel_2)
        self.dropout = nn.Dropout(cfg.dropout)
        self.out = nn.Linear(cfg.channels, cfg.out_dim)

    def forward(self, feats: Tensor) -> Tensor:
        """Audio features (B, T, in_dim) -> speech embeddings (B, T, out_dim); frame t sees frames <= t."""
        hidden = self.dropout(F.elu(self.conv_1(feats.transpose(1, 2))))
        hidden = self.dropout(F.elu(self.conv_2(hidden)))
        return self.out(hidden.transpose(1, 2))

    def init_state(self, batch: int) -> SpeechState:
        """The state of `batch` streams that have heard nothing yet."""
        return SpeechState(conv_1=self.conv_1.init_state(batch), conv_2=self.conv_2.init_state(batch))

    def step(self, frame: Tensor, state: SpeechState) -> tuple[Tensor, SpeechState]:
        """One audio feature frame (B, in_dim) -> its speech embedding (B, out_dim)."""
        hidden, _ = self.conv_1.step(frame, state.conv_1)
        hidden, _ = self.conv_2.step(self.dropout(F.elu(hidden)), state.conv_2)
        return self.out(self.dropout(F.elu(hidden))), state


class StyleEncoder(nn.Module):
    """Motion clip -> Gaussian q(z | clip): 2x[Conv1d -> dropout -> ReLU -> LayerNorm] -> BiGRU ->
    mean over time -> Linear -> (mu, logvar). Run once per exemplar, offline, so it need not be causal.

    The BiGRU outputs are averaged over all frames (rather than taking the final states) so every
    frame of the exemplar counts equally and clips of any length (128-512 and beyond) summarise alike.
    """

    def __init__(self, cfg: StyleEncoderConfig, pose_dim: int) -> None:
        super().__init__()
        self.pose_dim = pose_dim
        pad = cfg.kernel // 2
        self.conv_1 = nn.Conv1d(pose_dim, cfg.conv_channels, cfg.kernel, padding=pad)
        self.norm_1 = nn.LayerNorm(cfg.conv_channels)
        self.conv_2 = nn.Conv1d(cfg.conv_channels, cfg.conv_channels, cfg.kernel, padding=pad)
        self.norm_2 = nn.LayerNorm(cfg.conv_channels)
        self.dropout = nn.Dropout(cfg.dropout)
        self.gru = nn.GRU(cfg.conv_channels, cfg.gru_size, batch_first=True, bidirectional=True)
        self.head = nn.Linear(2 * cfg.gru_size, 2 * cfg.latent_dim)

    def _block(self, x: Tensor, conv: nn.Conv1d, norm: nn.LayerNorm) -> Tensor:
        """(B, M, C_in) -> (B, M, C_out): Conv1d -> dropout -> ReLU -> LayerNorm over channels."""
        return norm(F.relu(self.dropout(conv(x.transpose(1, 2)))).transpose(1, 2))

    def forward(self, motion: Tensor) -> tuple[Tensor, Tensor]:
        """Normalised motion features (B, M, pose_dim) -> (mu, logvar), each (B, latent_dim)."""
        _check_features(motion, self.pose_dim, "style clip features")
        hidden = self._block(self._block(motion, self.conv_1, self.norm_1), self.conv_2, self.norm_2)
        outputs, _ = self.gru(hidden)
        mu, logvar = self.head(outputs.mean(dim=1)).chunk(2, dim=-1)
        return mu, logvar

    @staticmethod
    def sample(
        mu: Tensor, logvar: Tensor, generator: torch.Generator | int | None = None, temperature: float = 1.0
    ) -> Tensor:
        """e = mu + temperature * sigma * eps (eps ~ N(0, I)); temperature 1 is the training sample,
        0 returns mu. `generator` is a torch.Generator, a seed (reproducible variations) or None."""
        if isinstance(generator, int):
            generator = torch.Generator(device=mu.device).manual_seed(generator)
        eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype, device=mu.device)
        return mu + temperature * torch.exp(0.5 * logvar) * eps


class GestureGenerator(StreamingModule[GeneratorState]):
    """Autoregressive GRU stack: input [s_t, y_{t-1}], layer l's output h_l is modulated by FiLM,
    o_l = (1 + gamma_l) * h_l + beta_l (so zero FiLM is the identity), o_l feeds layer l+1, and a
    Linear maps the last o to y_t. The recurrent state is the unmodulated h_l. It always runs on
    its own predictions (no teacher forcing), in training exactly as live.

    FiLM reads the *condition*: the style embedding, followed by the choice latent of this frame when the model has
    one (model/nets/choices.py). A style embedding alone is accepted everywhere and means the choice latent's prior
    mean (zeros), the model's most typical choice."""

    def __init__(self, cfg: GeneratorConfig, speech_dim: int, latent_dim: int, pose_dim: int) -> None:
        super().__init__()
        self.speech_dim, self.latent_dim, self.pose_dim = speech_dim, latent_dim, pose_dim
        self.choice_dim = cfg.choice_dim
        self.cond_dim = latent_dim + cfg.choice_dim
        self.gru_size = cfg.gru_size
        sizes = [speech_dim + pose_dim] + [cfg.gru_size] * (cfg.layers - 1)
        self.cells = nn.ModuleList(nn.GRUCell(size, cfg.gru_size) for size in sizes)
        self.film = nn.ModuleList(nn.Linear(self.cond_dim, 2 * cfg.gru_size) for _ in sizes)
        self.dropout = nn.Dropout(cfg.dropout)
        self.out = nn.Linear(cfg.gru_size, pose_dim)

    def condition(self, style: Tensor, choice: Tensor | None = None) -> Tensor:
        """The FiLM input (..., cond_dim): a style embedding (..., latent) with the choice latent (..., choice_dim)
        appended, zeros when `choice` is None; a full condition is returned as it is."""
        if style.shape[-1] == self.cond_dim and choice is None:
            return style
        if style.shape[-1] != self.latent_dim:
            raise GesturecastError(
                f"style embedding must have {self.latent_dim} values (or {self.cond_dim} with the choice latent), "
                f"got {style.shape[-1]}"
            )
        if choice is None:
            choice = style.new_zeros(*style.shape[:-1], self.choice_dim)
        return torch.cat([style, choice], dim=-1)

    def batch_condition(self, style: Tensor, batch: int) -> Tensor:
        """The FiLM input of `batch` streams (batch, cond_dim) from a style embedding or condition, (·,) or (batch, ·);
        another shape is a GesturecastError."""
        return _rows(self.condition(style), batch, self.cond_dim, "style condition")

    def film_params(self, condition: Tensor) -> tuple[Tensor, Tensor]:
        """Condition (B, cond_dim), or a style embedding (see `condition`) -> (gamma, beta), each (layers, B, H);
        computed once per style and choice, not per frame."""
        condition = self.condition(condition)
        gamma, beta = torch.stack([film(condition) for film in self.film]).chunk(2, dim=-1)
        return gamma, beta

    def _advance(
        self, speech: Tensor, prev: Tensor, hidden: list[Tensor], gamma: Tensor, beta: Tensor
    ) -> tuple[Tensor, list[Tensor]]:
        """One frame of the cell math shared by forward and step: returns y_t and the new hiddens."""
        x = torch.cat([speech, prev], dim=-1)
        new_hidden = []
        for layer, cell in enumerate(self.cells):
            h = cell(x, hidden[layer])
            new_hidden.append(h)
            x = self.dropout((1.0 + gamma[layer]) * h + beta[layer])
        return self.out(x), new_hidden

    def forward(self, speech: Tensor, style: Tensor, y0: Tensor, choices: Tensor | None = None) -> Tensor:
        """Speech embeddings (B, T, S), style (B, latent) or (latent,), y_{-1} (B, D) or (D,), and the choice latent
        of every frame (B, T, choice_dim; None: zeros) -> poses (B, T, D)."""
        batch, frames = speech.shape[:2]
        state = self.init_state(batch, style, y0)
        hidden, prev = list(state.hidden.unbind(0)), state.prev
        films = [(state.gamma, state.beta)] * frames
        if choices is not None and self.choice_dim > 0:
            styles = _rows(style, batch, self.latent_dim, "style embedding")[:, None].expand(batch, frames, -1)
            gamma, beta = self.film_params(self.condition(styles, choices))
            films = list(zip(gamma.unbind(2), beta.unbind(2)))  # one op to differentiate, not one slice per frame
        outputs = []
        for t, (gamma, beta) in enumerate(films):
            prev, hidden = self._advance(speech[:, t], prev, hidden, gamma, beta)
            outputs.append(prev)
        return torch.stack(outputs, dim=1)

    def init_state(self, batch: int, style: Tensor, y0: Tensor) -> GeneratorState:
        """Zero hiddens, y_{-1} = y0 (the normalised rest pose of `PretrainedModel.initial_pose`) and FiLM
        cached from `style`."""
        gamma, beta = self.film_params(self.batch_condition(style, batch))
        return GeneratorState(
            hidden=new_zeros(self, len(self.cells), batch, self.gru_size),
            prev=_rows(y0, batch, self.pose_dim, "initial pose features").clone(),
            gamma=gamma,
            beta=beta,
        )

    def restyle(self, state: GeneratorState, style: Tensor) -> GeneratorState:
        """Replace the cached FiLM with that of a new style or condition (B, ·) or (·,), keeping the motion state."""
        state.gamma, state.beta = self.film_params(self.batch_condition(style, state.prev.shape[0]))
        return state

    def step(self, speech: Tensor, state: GeneratorState) -> tuple[Tensor, GeneratorState]:
        """One speech embedding (B, S) -> y_t (B, D), advancing the hiddens and y_{t-1}."""
        y, hidden = self._advance(speech, state.prev, list(state.hidden.unbind(0)), state.gamma, state.beta)
        state.hidden, state.prev = torch.stack(hidden), y
        return y, state


class GestureModel(StreamingModule[GestureState]):
    """Speech encoder + style encoder + generator. The pose feature size comes from the skeleton."""

    def __init__(self, cfg: ModelConfig, pose_dim: int) -> None:
        super().__init__()
        if pose_dim < 1:
            raise GesturecastError(f"pose feature dimension must be >= 1, got {pose_dim}")
        self.cfg, self.pose_dim = cfg, pose_dim
        self.speech_encoder = SpeechEncoder(cfg.speech_encoder)
        self.style_encoder = StyleEncoder(cfg.style_encoder, pose_dim)
        self.generator = GestureGenerator(
            cfg.generator, cfg.speech_encoder.out_dim, cfg.style_encoder.latent_dim, pose_dim
        )
        g = cfg.generator
        self.choice_encoder = (
            ChoiceEncoder(pose_dim, g.choice_channels, g.choice_dim, g.choice_frames, g.hand_choice)
            if g.choice_dim > 0
            else None
        )
        self.choice_prior = (
            ChoicePrior(cfg.style_encoder.latent_dim, g.choice_prior_channels, g.choice_dim)
            if g.choice_dim > 0 and g.choice_prior_channels > 0
            else None
        )

    def choice_prior_of(self, style: Tensor) -> tuple[Tensor, Tensor]:
        """Mean and standard deviation (..., choice_dim) of the choice latent's prior for style embeddings
        (..., latent): the learned prior's when the model has one, else N(0, I)'s."""
        if self.choice_prior is None:
            zeros = style.new_zeros(*style.shape[:-1], self.cfg.generator.choice_dim)
            return zeros, zeros + 1.0
        return self.choice_prior.mean_and_scale(style)

    def choice_latent(self, style: Tensor, noise: Tensor) -> Tensor:
        """The choice latent (..., choice_dim) a stream with this style embedding (..., latent) steps with, from its
        seeded standard-normal noise (`prior_latent` over `choice_prior_of`)."""
        return prior_latent(*self.choice_prior_of(style), noise)

    def encode_style(self, style_clip: Tensor) -> tuple[Tensor, Tensor]:
        """Style clip motion features (B, M, D) -> (mu, logvar); at inference mu is the embedding."""
        return self.style_encoder(style_clip)

    def generate(
        self, audio_feats: Tensor, style_embedding: Tensor, y0: Tensor, choices: Tensor | None = None
    ) -> Tensor:
        """Offline generation: audio features (B, T, 81), a style embedding (B, latent) or (latent,),
        y_{-1} (B, D) or (D,), the choice latent per frame (B, T, choice_dim; None: zeros) -> pose features
        (B, T, D); equals stepping `step` over the frames, restyled with each frame's condition."""
        _check_features(audio_feats, self.speech_encoder.in_dim, "audio features")
        return self.generator(self.speech_encoder(audio_feats), style_embedding, y0, choices)

    def forward(
        self, audio_feats: Tensor, style_clip: Tensor, y0: Tensor, target: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor, ChoiceTerms | None]:
        """Training pass -> (pred (B, T, D), mu, logvar, the choice latent's posterior and prior per segment or None):
        the style is mu + sigma * eps in training mode, mu in eval; the choice latent is sampled from its posterior
        on `target` (the normalised target motion, B, T, D) when the model has one and a target is given, and its
        prior is the learned prior's for that style (N(0, I) without one)."""
        mu, logvar = self.encode_style(style_clip)
        style = StyleEncoder.sample(mu, logvar) if self.training else mu
        if self.choice_encoder is None or target is None:
            return self.generate(audio_feats, style, y0), mu, logvar, None
        choice_mu, choice_logvar = self.choice_encoder(target)
        segments = StyleEncoder.sample(choice_mu, choice_logvar) if self.training else choice_mu
        g = self.cfg.generator
        choices = choice_path(segments, audio_feats.shape[1], g.choice_frames, g.choice_blend)
        if self.choice_prior is None:
            prior_mu, prior_logvar = torch.zeros_like(choice_mu), torch.zeros_like(choice_logvar)
        else:
            prior_mu, prior_logvar = (p[:, None].expand_as(choice_mu) for p in self.choice_prior(style))
        terms = ChoiceTerms(choice_mu, choice_logvar, prior_mu, prior_logvar)
        return self.generate(audio_feats, style, y0, choices), mu, logvar, terms

    def init_state(self, batch: int, style_embedding: Tensor, y0: Tensor) -> GestureState:
        """State of `batch` live streams with the FiLM of `style_embedding` cached and y_{-1} = y0."""
        return GestureState(
            speech=self.speech_encoder.init_state(batch),
            generator=self.generator.init_state(batch, style_embedding, y0),
        )

    def restyle(self, state: GestureState, style_embedding: Tensor) -> GestureState:
        """Switch a live stream to another (e.g. crossfaded) style embedding without resetting its motion."""
        self.generator.restyle(state.generator, style_embedding)
        return state

    def step(self, audio_frame: Tensor, state: GestureState) -> tuple[Tensor, GestureState]:
        """One audio feature frame (B, 81) -> pose features y_t (B, D)."""
        speech, _ = self.speech_encoder.step(audio_frame, state.speech)
        pose, _ = self.generator.step(speech, state.generator)
        return pose, state


def parameter_counts(model: nn.Module) -> dict[str, int]:
    """Number of parameters of each direct sub-module of `model`, plus "total"."""
    counts = {name: sum(p.numel() for p in child.parameters()) for name, child in model.named_children()}
    counts["total"] = sum(p.numel() for p in model.parameters())
    return counts
