"""The exported actor network, run with numpy alone: the form a policy takes inside Catom firmware.

The file is a ``.npz`` archive (no pickled objects): the weight matrices and biases of each layer
(``w0, b0, w1, b1, ...``; int8 or float16 weights when quantised, with per-row scales for int8)
and a JSON ``meta`` string naming the format version, the observation layout it was trained on,
the activation and the action count. Loading converts everything to float32, because numpy's
float16 arithmetic is several times slower than float32.
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..sim.input_files import LIMITS, InputFileError, read_bounded
from ..sim.observation import LAYOUTS, LayoutMismatchError, ObservationLayout
from ..sim.output_files import write_bytes
from .policy_file import PolicyFileError, read_policy_arrays

FORMAT = "catomnav-policy"
FORMAT_VERSION = 1
WEIGHT_DTYPES = ("float32", "float16", "int8")
DEFAULT_POLICY = "default"


@dataclass
class NumpyPolicy:
    """A tanh MLP actor: ``logits = W_n tanh(... tanh(W_0 x + b_0) ...) + b_n``, argmax over valid actions."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    layout: ObservationLayout
    meta: dict[str, Any]

    @property
    def n_parameters(self) -> int:
        return sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True))

    def flatten(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Concatenate the observation keys in the layout's (sorted) order, as SB3 does."""
        return np.concatenate([np.asarray(obs[key], dtype=np.float32).reshape(-1) for key, _ in self.layout.keys])

    def logits(self, x: np.ndarray) -> np.ndarray:
        """Forward pass on one flat observation or a batch of them (rows)."""
        h = x
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w.T + b
            if k < last:
                h = np.tanh(h)
        return h

    def act(self, obs: dict[str, np.ndarray], mask: np.ndarray) -> int:
        """The most probable valid action (deterministic, as in evaluation)."""
        if not np.any(mask):
            raise ValueError("no valid action: the mask is all false")
        logits = self.logits(self.flatten(obs))
        return int(np.argmax(np.where(mask, logits, -np.inf)))

    def act_batch(self, flat_obs: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return np.argmax(np.where(masks, self.logits(flat_obs), -np.inf), axis=1)

    def check_layout(self, layout: ObservationLayout) -> None:
        layout.check(self.layout.describe())

    # --- files ------------------------------------------------------------------------------
    def to_bytes(self, weight_dtype: str = "float32") -> bytes:
        if weight_dtype not in WEIGHT_DTYPES:
            raise ValueError(f"weight dtype must be one of {', '.join(WEIGHT_DTYPES)}")
        arrays: dict[str, np.ndarray] = {}
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if weight_dtype == "int8":
                scale = np.maximum(np.abs(w).max(axis=1), 1e-12) / 127.0
                arrays[f"w{k}"] = np.round(w / scale[:, None]).astype(np.int8)
                arrays[f"w{k}_scale"] = scale.astype(np.float32)
            else:
                arrays[f"w{k}"] = w.astype(weight_dtype)
            arrays[f"b{k}"] = b.astype(np.float32)
        meta = {**self.meta, "format": FORMAT, "version": FORMAT_VERSION, "layout": self.layout.describe()}
        meta["weight_dtype"] = weight_dtype
        arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        return buffer.getvalue()

    def save(self, path: str | os.PathLike[str], weight_dtype: str = "float32") -> int:
        """Write atomically; returns the file size in bytes."""
        data = self.to_bytes(weight_dtype)
        write_bytes(path, data)
        return len(data)

    @classmethod
    def from_bytes(cls, data: bytes, source: str = "policy") -> NumpyPolicy:
        """A policy from archive bytes, every size, header and shape checked first (see ``policy_file``)."""
        arrays = read_policy_arrays(data, source)
        meta = arrays.meta
        if meta.get("format") != FORMAT:
            raise PolicyFileError(f"{source}: not a catomnav policy file (its meta names no catomnav-policy format)")
        if meta.get("version") != FORMAT_VERSION:
            raise PolicyFileError(
                f"{source}: policy format version {str(meta.get('version'))[:40]}; this catomnav reads {FORMAT_VERSION}"
            )
        if meta.get("weight_dtype", "float32") not in WEIGHT_DTYPES or meta.get("activation", "tanh") != "tanh":
            raise PolicyFileError(f"{source}: meta names a weight type or activation this catomnav does not know")
        layout_meta = meta.get("layout")
        if not isinstance(layout_meta, dict) or layout_meta.get("name") not in LAYOUTS:
            name = layout_meta.get("name") if isinstance(layout_meta, dict) else layout_meta
            raise LayoutMismatchError(f"{source} was trained on an unknown observation layout {str(name)[:80]!r}")
        layout = LAYOUTS[layout_meta["name"]]
        try:
            layout.check(layout_meta)
        except LayoutMismatchError as error:
            raise LayoutMismatchError(f"{source}: {error}") from None
        weights = [
            w.astype(np.float32) * (1.0 if s is None else s[:, None])
            for w, s in zip(arrays.weights, arrays.scales, strict=True)
        ]
        biases = [b.astype(np.float32) for b in arrays.biases]
        if weights[0].shape[1] != layout.input_size or weights[-1].shape[0] != layout.n_actions:
            raise PolicyFileError(f"{source}: network shapes do not match observation layout {layout.name}")
        return cls(weights, biases, layout, meta)


SHIPPED_POLICIES = {"direct": "default.npz", "mm": "hop.npz"}  # the file ``default`` names, by route


def default_policy_bytes(route: str = "direct") -> bytes:
    return resources.files(__package__).joinpath(f"data/{SHIPPED_POLICIES[route]}").read_bytes()


def load_policy(path: str | os.PathLike[str], route: str = "direct") -> NumpyPolicy:
    """Load ``default`` (shipped in the package), a policy file, or a training run directory.

    ``default`` is the shipped policy of the ``route``: the paper's task (``direct``, towards the
    goal) or the hop task (``mm``, hop by hop along the planner's meta-module route).
    """
    if str(path) == DEFAULT_POLICY:
        name = "the default policy" if route == "direct" else f"the default policy of route {route}"
        return NumpyPolicy.from_bytes(default_policy_bytes(route), name)
    p = Path(path)
    if p.is_dir():
        p = p / "policy.npz"
    if not p.is_file():
        raise PolicyFileError(f"{path}: no policy there (give a policy.npz file, a training run directory, or 'default')")
    try:
        data = read_bounded(p, LIMITS.policy_bytes, "policy file")
    except InputFileError as error:
        raise PolicyFileError(str(error)) from None
    return NumpyPolicy.from_bytes(data, str(path))
