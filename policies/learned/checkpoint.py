"""The shared candidate scorer and its checkpoint format (weights + JSON, never unpickled).

A learned selector is one small MLP ``score = f(features)`` applied to every candidate's feature
vector (:mod:`iknap_policies.learned.features`), so its parameters do not depend on n or m.

Checkpoint = a folder with two files:

* ``weights.npz`` -- the MLP's arrays ``w0, b0, w1, b1, ...`` (``w_k`` is ``[in, out]``), read
  with ``numpy.load(allow_pickle=False)``: a crafted file cannot run code, it can only fail to
  load (SB3's ``PPO.load`` and plain ``torch.load`` unpickle objects and so could);
* ``meta.json`` -- ``format``, ``method``, ``features`` (the column names, checked against
  :data:`~iknap_policies.learned.features.FEATURES`), ``hidden``, ``activation``, ``log_std``
  (exploration of ``ppo_knapsack``'s scores) and a free ``training`` record (command, seed,
  timesteps, wall time, versions).

Inference is numpy (no torch needed to evaluate a checkpoint); training builds the same network
in torch (:func:`torch_mlp`) and exports it with :func:`save_checkpoint`.

The checkpoints trained for the release live in ``policies/learned/checkpoints/<method>/``;
:func:`shipped_checkpoint` returns that folder, and ``iknap_policies.make("ppo_knapsack")`` /
``iknap_policies.make("ppo")`` load it when no ``path`` is given.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from iknap_policies.learned.features import FEATURES, N_FEATURES

__all__ = [
    "CHECKPOINT_FORMAT",
    "METHODS",
    "Scorer",
    "load_checkpoint",
    "save_checkpoint",
    "shipped_checkpoint",
    "torch_mlp",
]

#: version of the checkpoint layout (weights.npz + meta.json)
CHECKPOINT_FORMAT = 2
METHODS = ("ppo", "ppo_knapsack")
ACTIVATIONS = ("tanh", "relu")
_SHIPPED = Path(__file__).resolve().parent / "checkpoints"


def shipped_checkpoint(method: str) -> Path:
    """The folder of the checkpoint of ``method`` shipped in the package."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    return _SHIPPED / method


@dataclass
class Scorer:
    """``score(x)``: the MLP over feature rows ``x [N, F]`` -> ``[N]`` (float64)."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    activation: str = "tanh"
    log_std: float = -1.0
    meta: dict[str, Any] = field(default_factory=dict)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        z = np.asarray(x, dtype=np.float64)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            z = z @ w + b
            if k < last:
                z = np.tanh(z) if self.activation == "tanh" else np.maximum(z, 0.0)
        return z[:, 0]

    @property
    def hidden(self) -> tuple[int, ...]:
        return tuple(int(w.shape[1]) for w in self.weights[:-1])


def torch_mlp(hidden: Sequence[int], activation: str = "tanh"):  # -> torch.nn.Sequential
    """The scorer as a torch module (``Linear`` layers named ``0, 2, 4, ...``)."""
    import torch.nn as nn

    if activation not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {list(ACTIVATIONS)}, got {activation!r}")
    layers: list[Any] = []
    width = N_FEATURES
    for h in hidden:
        layers += [nn.Linear(width, int(h)), nn.Tanh() if activation == "tanh" else nn.ReLU()]
        width = int(h)
    layers.append(nn.Linear(width, 1))
    return nn.Sequential(*layers)


def scorer_from_torch(module: Any, activation: str, log_std: float = -1.0) -> Scorer:
    """The numpy :class:`Scorer` with ``module``'s current parameters."""
    import torch.nn as nn

    linears = [m for m in module if isinstance(m, nn.Linear)]
    return Scorer([lin.weight.detach().cpu().double().numpy().T.copy() for lin in linears],
                  [lin.bias.detach().cpu().double().numpy().copy() for lin in linears],
                  activation, float(log_std))


def save_checkpoint(folder: str | os.PathLike[str], scorer: Scorer, method: str,
                    training: Mapping[str, Any] | None = None) -> Path:
    """Write ``weights.npz`` + ``meta.json`` into ``folder`` (created); returns the folder."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    for k, (w, b) in enumerate(zip(scorer.weights, scorer.biases, strict=True)):
        arrays[f"w{k}"] = np.asarray(w, dtype=np.float64)
        arrays[f"b{k}"] = np.asarray(b, dtype=np.float64)
    np.savez(out / "weights.npz", **arrays)
    meta = {"format": CHECKPOINT_FORMAT, "method": method, "features": list(FEATURES),
            "hidden": list(scorer.hidden), "activation": scorer.activation,
            "log_std": float(scorer.log_std), "training": dict(training or {})}
    (out / "meta.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return out


def _bad(path: Path, why: str) -> ValueError:
    return ValueError(f"checkpoint {str(path)!r}: {why}")


def load_checkpoint(path: str | os.PathLike[str], method: str) -> Scorer:
    """Load the checkpoint folder ``path`` (or its ``meta.json`` / ``weights.npz``) of
    ``method``. ValueError naming the path for a missing, unreadable, inconsistent or foreign
    checkpoint (another method, other features, an old SB3 ``model.zip``)."""
    p = Path(path)
    if p.is_file() and p.name in ("meta.json", "weights.npz"):
        p = p.parent
    if p.is_file() and p.suffix == ".zip":
        raise _bad(p, "is an SB3 zip (checkpoint format 1, unpickled on load); this release "
                      "loads only weights.npz + meta.json folders written by "
                      "python -m iknap_policies.learned.train")
    if not (p / "meta.json").is_file() or not (p / "weights.npz").is_file():
        raise _bad(p, "not found (expected a folder with weights.npz and meta.json written by "
                      "python -m iknap_policies.learned.train)")
    try:
        meta = json.loads((p / "meta.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _bad(p, f"meta.json is not valid JSON: {exc}") from exc
    if not isinstance(meta, dict):
        raise _bad(p, "meta.json must hold a JSON object")
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise _bad(p, f"format {meta.get('format')!r}; this release reads format "
                      f"{CHECKPOINT_FORMAT}")
    if meta.get("method") != method:
        raise _bad(p, f"was trained as {meta.get('method')!r}, not {method!r}; load it with "
                      f"iknap_policies.make({meta.get('method')!r}, path=...)")
    if meta.get("features") != list(FEATURES):
        raise _bad(p, f"was trained on features {meta.get('features')!r}; this release "
                      f"computes {list(FEATURES)}")
    activation = meta.get("activation")
    if activation not in ACTIVATIONS:
        raise _bad(p, f"activation {activation!r}; allowed: {list(ACTIVATIONS)}")
    hidden = meta.get("hidden")
    if not (isinstance(hidden, list) and all(isinstance(h, int) and h > 0 for h in hidden)):
        raise _bad(p, f"hidden must be a list of positive integers, got {hidden!r}")
    log_std = meta.get("log_std", -1.0)
    if not (isinstance(log_std, int | float) and math.isfinite(log_std)):
        raise _bad(p, f"log_std must be a finite number, got {log_std!r}")
    try:
        with np.load(p / "weights.npz", allow_pickle=False) as data:
            arrays = {k: np.asarray(data[k]) for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise _bad(p, f"weights.npz cannot be read without unpickling: "
                      f"{type(exc).__name__}: {exc}") from exc
    widths = [N_FEATURES, *hidden, 1]
    weights, biases = [], []
    for k in range(len(widths) - 1):
        w, b = arrays.get(f"w{k}"), arrays.get(f"b{k}")
        want_w, want_b = (widths[k], widths[k + 1]), (widths[k + 1],)
        if w is None or b is None or w.shape != want_w or b.shape != want_b:
            raise _bad(p, f"layer {k}: expected w{k} {want_w} and b{k} {want_b}, got "
                          f"{None if w is None else w.shape} and "
                          f"{None if b is None else b.shape}")
        if w.dtype.kind != "f" or b.dtype.kind != "f" or not (
                np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise _bad(p, f"layer {k}: weights must be finite floats")
        weights.append(w.astype(np.float64))
        biases.append(b.astype(np.float64))
    extra = sorted(set(arrays) - {f"{c}{k}" for k in range(len(widths) - 1) for c in "wb"})
    if extra:
        raise _bad(p, f"unexpected arrays {extra} in weights.npz")
    return Scorer(weights, biases, activation, float(log_std), meta)
