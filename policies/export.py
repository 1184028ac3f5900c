"""Export the actor of a trained MaskablePPO policy to the numpy-only firmware form (needs torch)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th

from ..sim.observation import ObservationLayout
from .numpy_policy import NumpyPolicy


def export_actor(policy: Any, layout: ObservationLayout, meta: dict[str, Any] | None = None) -> NumpyPolicy:
    """The actor path of an SB3 ``MultiInputPolicy`` (flatten, tanh MLP, action head) as numpy arrays.

    Only plain ``Linear``/``Tanh`` stacks are supported: that is what the firmware runs.
    """
    layers = [*policy.mlp_extractor.policy_net, policy.action_net]
    weights, biases = [], []
    for layer in layers:
        if isinstance(layer, th.nn.Linear):
            weights.append(layer.weight.detach().cpu().numpy().astype(np.float32).copy())
            biases.append(layer.bias.detach().cpu().numpy().astype(np.float32).copy())
        elif not isinstance(layer, th.nn.Tanh):
            raise ValueError(f"cannot export a {type(layer).__name__} layer: the firmware runs tanh MLPs only")
    return NumpyPolicy(weights, biases, layout, {"activation": "tanh", **(meta or {})})
