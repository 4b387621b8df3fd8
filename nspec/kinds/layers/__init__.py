"""Layer kinds: one module per kind (conv2d, conv1d, dense, avg_pool2d, flatten), registered in LAYERS.

What a kind declares is in :mod:`nspec.kinds.layers.base`. The spec models
(nspec/schema/models.py) build the layer union from this registry, check
infers shapes through it, lowering converts weights and builds ops through
it, and each target keeps a ``LAYER_KERNELS`` table keyed by IR op class
name (``nspec.targets.<name>.LAYER_KERNELS``). Adding a layer kind is one
module here plus one entry in each target's table (or a declared refusal).

:func:`forward` is the plain numpy reference of every layer op.
"""

from __future__ import annotations

import numpy as np

from .base import LAYERS, LayerKind, ShapeError, load_kinds, pair
from ...schema import models as _models  # noqa: F401  (the spec models load every kind: see load_kinds)


def op_kinds() -> dict[str, LayerKind]:
    """IR op class name -> the layer kind whose op it is (Reshape: flatten's, also a stack's input selection)."""
    return {k.op.__name__: k for k in LAYERS.values()}


def forward(o, x: np.ndarray) -> np.ndarray:
    """The numpy reference of layer op ``o`` (not its neuron) on the flat input ``x``."""
    return op_kinds()[type(o).__name__].forward(o, x)

__all__ = ["LAYERS", "LayerKind", "ShapeError", "forward", "load_kinds", "op_kinds", "pair"]
