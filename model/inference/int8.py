"""int8 inference: dynamic quantisation of the gesture generator's GRU cells and output Linear.

A paper-size generator step is bound by reading ≈42 MB of fp32 weights per frame (docs/design.md, "Performance"); int8
weights are a quarter of that. Dynamic quantisation (torch.ao.quantization.quantize_dynamic) stores
each weight matrix as int8 with one scale per tensor and quantises the activations on the fly, and
torch has dynamic kernels for nn.GRUCell, so the cells keep their exact structure and API. The FiLM
Linears run once per style and the speech encoder is tiny: both stay fp32, which keeps the error
where the bytes are.
"""

from __future__ import annotations

import copy
import warnings

import torch
from torch import nn

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.nets.networks import GestureModel

#: Sub-modules of GestureModel.generator that are quantised.
QUANTIZED = ("cells", "out")


def quantize_model(model: GestureModel) -> GestureModel:
    """An eval-mode copy of `model` whose generator GRU cells and output Linear run in int8 (the
    original is untouched); `step`, `generate`, `init_state` and `restyle` work as before."""
    try:
        from torch.ao.quantization import default_dynamic_qconfig, quantize_dynamic
    except ImportError:
        raise GesturecastError(
            f"int8 needs torch.ao.quantization, which torch {torch.__version__} does not have: use --precision fp32"
        ) from None
    quantized = copy.deepcopy(model).eval()
    with warnings.catch_warnings():
        # torch marks eager-mode quantisation deprecated (in favour of torchao) but still ships it.
        warnings.simplefilter("ignore", (DeprecationWarning, UserWarning))
        quantized.generator = quantize_dynamic(
            quantized.generator, {name: default_dynamic_qconfig for name in QUANTIZED}, dtype=torch.qint8
        )
    return quantized


def is_quantized(model: nn.Module) -> bool:
    """Whether any sub-module of `model` is a dynamically quantised module."""
    return any(type(m).__module__.startswith("torch.ao.nn.quantized") for m in model.modules())
