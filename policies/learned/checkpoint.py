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
from typing import Any, Literal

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
    np.savez(out / "weights.npz", **arrays)  # type: ignore[arg-type]  # names are weights
    meta = {"format": CHECKPOINT_FORMAT, "method": method, "features": list(FEATURES),
            "hidden": list(scorer.hidden), "activation": scorer.activation,
            "log_std": float(scorer.log_std), "training": dict(training or {})}
    (out / "meta.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return out


class _Refused(ValueError):
    """A checkpoint refused by this module (its message names the path)."""


def _bad(path: Path, why: str) -> ValueError:
    return _Refused(f"checkpoint {str(path)!r}: {why}")


#: limits of what :func:`load_checkpoint` reads; a checkpoint beyond them is refused before
#: its data is read (the shipped ones are ~40 KB of weights and ~2 KB of meta.json)
META_MAX_BYTES = 256 << 10  # meta.json file size
META_MAX_DEPTH = 32  # nesting of JSON objects and arrays in meta.json
WEIGHTS_MAX_BYTES = 64 << 20  # all arrays of weights.npz together, uncompressed
MAX_LAYERS = 16  # hidden layers
MAX_WIDTH = 4096  # units per hidden layer
NPY_MAX_HEADER = 4096  # bytes of one .npy header inside weights.npz
LOG_STD_RANGE = (-20.0, 2.0)  # exp(log_std) is the exploration std of ppo_knapsack's scores
_FLOAT_DTYPES = ("<f4", "<f8", ">f4", ">f8")


def _json_depth(value: Any, limit: int) -> int:
    """The nesting depth of the parsed JSON ``value`` (lists and dicts), without recursion;
    stops counting past ``limit``."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict | list):
            deepest = max(deepest, depth)
            if deepest > limit:
                break
            stack.extend((v, depth + 1) for v in (item.values() if isinstance(item, dict)
                                                   else item))
    return deepest


def _read_meta(p: Path) -> dict[str, Any]:
    path = p / "meta.json"
    try:
        with path.open("rb") as f:
            raw = f.read(META_MAX_BYTES + 1)
    except OSError as exc:
        raise _bad(p, f"meta.json cannot be read: {exc}") from exc
    if len(raw) > META_MAX_BYTES:
        raise _bad(p, f"meta.json is larger than {META_MAX_BYTES} bytes (the limit)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _bad(p, f"meta.json is not valid JSON: {exc}") from exc
    too_deep = f"meta.json nests deeper than {META_MAX_DEPTH} levels (the limit)"
    try:  # json's C parser: linear in the (capped) size, a RecursionError past ~1000 levels
        meta = json.loads(text)
    except RecursionError:
        raise _bad(p, too_deep) from None
    except ValueError as exc:  # JSONDecodeError, an integer too long
        raise _bad(p, f"meta.json is not valid JSON: {exc}") from exc
    if _json_depth(meta, META_MAX_DEPTH) > META_MAX_DEPTH:
        raise _bad(p, too_deep)
    if not isinstance(meta, dict):
        raise _bad(p, "meta.json must hold a JSON object")
    return meta


def _read_weights(p: Path, shapes: Mapping[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
    """The arrays of ``weights.npz``, exactly the names and shapes of ``shapes`` (float32 or
    float64). The names come from the zip directory, then every dtype, shape and size from the
    ``.npy`` headers (each read up to :data:`NPY_MAX_HEADER` bytes), all before any array data
    is read; an entry is then read only up to the size its header implies (a zip bomb is
    never inflated); nothing is unpickled."""
    path = p / "weights.npz"
    want_bytes = sum(8 * math.prod(s) for s in shapes.values())

    def bad(why: str) -> ValueError:
        return _bad(p, f"weights.npz cannot be read without unpickling: {why}")

    try:
        size = path.stat().st_size
    except OSError as exc:
        raise bad(f"{type(exc).__name__}: {exc}") from exc
    if size > want_bytes + NPY_MAX_HEADER * len(shapes) + (64 << 10):
        raise bad(f"the file has {size} bytes; the architecture in meta.json needs at most "
                  f"{want_bytes} bytes of float64 arrays")
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            infos = {i.filename: i for i in zf.infolist()}
            names = [i.filename for i in zf.infolist()]
            extra = sorted(set(names) - {f"{k}.npy" for k in shapes})
            if extra:
                raise _bad(p, f"unexpected arrays {[n.removesuffix('.npy') for n in extra]} "
                              f"in weights.npz; allowed: {sorted(shapes)}")
            if len(names) != len(infos):
                raise _bad(p, f"weights.npz must hold each of {sorted(shapes)} once; "
                              f"it holds {names}")
            headers = {}
            for name, shape in shapes.items():  # layer by layer: w0, b0, w1, b1, ...
                info = infos.get(f"{name}.npy")
                if info is None:
                    raise _bad(p, f"layer {name[1:]}: {name} is missing from weights.npz (the "
                                  f"architecture in meta.json implies {name} {shape})")
                if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                    raise bad(f"{info.filename} uses zip compression {info.compress_type}; "
                              "allowed: stored or deflated (numpy.savez / savez_compressed)")
                headers[name] = _read_header(zf, info, shape, bad)
            for name, (offset, fortran, dtype) in headers.items():
                arrays[name] = _read_data(zf, infos[f"{name}.npy"], offset, shapes[name],
                                          fortran, dtype, bad)
    except _Refused:
        raise
    except Exception as exc:  # BadZipFile, zlib.error, EOFError, OSError, ...
        raise bad(f"{type(exc).__name__}: {exc}") from exc
    return arrays


def _read_header(zf: zipfile.ZipFile, info: zipfile.ZipInfo, shape: tuple[int, ...],
                 bad: Any) -> tuple[int, bool, np.dtype]:
    """(data offset, fortran order, dtype) of the ``.npy`` entry ``info``, whose shape must
    be ``shape`` and whose size must be its header plus ``shape``'s data exactly."""
    import io
    import struct

    from numpy.lib import format as npy

    with zf.open(info) as f:
        prefix = f.read(8)  # magic string, major, minor
        if len(prefix) < 8 or prefix[:6] != b"\x93NUMPY" or prefix[6] not in (1, 2, 3):
            raise bad(f"{info.filename} is not a .npy array")
        size_len = 2 if prefix[6] == 1 else 4
        raw_len = f.read(size_len)
        if len(raw_len) < size_len:
            raise bad(f"{info.filename} is truncated")
        (header_len,) = struct.unpack("<H" if size_len == 2 else "<I", raw_len)
        if header_len > NPY_MAX_HEADER:
            raise bad(f"{info.filename} has a {header_len}-byte header; allowed: at most "
                      f"{NPY_MAX_HEADER}")
        header = f.read(header_len)
    if len(header) < header_len:
        raise bad(f"{info.filename} is truncated")
    buf = io.BytesIO(prefix + raw_len + header)
    version = npy.read_magic(buf)
    read = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
    got, fortran, dtype = read(buf, max_header_size=NPY_MAX_HEADER)  # ast.literal_eval
    if dtype.hasobject or dtype.str not in _FLOAT_DTYPES:
        raise bad(f"{info.filename} holds dtype {dtype}; allowed: float32 or float64 "
                  "arrays (an object array would be a pickle)")
    if tuple(got) != tuple(shape):
        raise bad(f"layer {info.filename[1:-4]}: {info.filename} has shape {tuple(got)}; the "
                  f"architecture in meta.json implies {tuple(shape)}")
    offset = 8 + size_len + header_len
    implied = offset + dtype.itemsize * math.prod(shape)
    if info.file_size != implied:
        raise bad(f"{info.filename} claims {info.file_size} bytes uncompressed; its header "
                  f"and meta.json imply {implied}")
    return offset, bool(fortran), dtype


def _read_data(zf: zipfile.ZipFile, info: zipfile.ZipInfo, offset: int,
               shape: tuple[int, ...], fortran: bool, dtype: np.dtype, bad: Any) -> np.ndarray:
    nbytes = dtype.itemsize * math.prod(shape)
    with zf.open(info) as f:
        f.read(offset)
        data = f.read(nbytes)
        if len(data) != nbytes or f.read(1):  # the read to the end checks the CRC too
            raise bad(f"{info.filename} is truncated ({len(data)} of {nbytes} data bytes)")
    order: Literal["F", "C"] = "F" if fortran else "C"
    return np.frombuffer(data, dtype=dtype).reshape(shape, order=order).astype(np.float64)


def load_checkpoint(path: str | os.PathLike[str], method: str) -> Scorer:
    """Load the checkpoint folder ``path`` (or its ``meta.json`` / ``weights.npz``) of
    ``method``. ValueError naming the path for a missing, unreadable, inconsistent, oversized
    or foreign checkpoint (another method, other features, an old SB3 ``model.zip``).

    Nothing is trusted: ``meta.json`` is read up to :data:`META_MAX_BYTES` and
    :data:`META_MAX_DEPTH` levels of nesting; its architecture (at most :data:`MAX_LAYERS`
    hidden layers of at most :data:`MAX_WIDTH` units, :data:`WEIGHTS_MAX_BYTES` of float64
    parameters) fixes the only array names and shapes ``weights.npz`` may hold, checked from
    the zip directory and the ``.npy`` headers before any data is read; ``log_std`` must lie in
    :data:`LOG_STD_RANGE`. Nothing is unpickled (no code in a checkpoint can run)."""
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
    meta = _read_meta(p)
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
    if not (isinstance(hidden, list) and len(hidden) <= MAX_LAYERS and all(
            type(h) is int and 0 < h <= MAX_WIDTH for h in hidden)):
        raise _bad(p, f"hidden must be a list of at most {MAX_LAYERS} integers in "
                      f"1..{MAX_WIDTH}, got {hidden!r}"[:300])
    log_std = meta.get("log_std", -1.0)
    lo, hi = LOG_STD_RANGE
    if not (isinstance(log_std, int | float) and not isinstance(log_std, bool)
            and math.isfinite(log_std) and lo <= log_std <= hi):
        raise _bad(p, f"log_std must be a finite number in [{lo}, {hi}], got {log_std!r}")
    widths = [N_FEATURES, *hidden, 1]
    shapes: dict[str, tuple[int, ...]] = {}
    for k in range(len(widths) - 1):
        shapes[f"w{k}"] = (widths[k], widths[k + 1])
        shapes[f"b{k}"] = (widths[k + 1],)
    n_bytes = sum(8 * math.prod(s) for s in shapes.values())
    if n_bytes > WEIGHTS_MAX_BYTES:
        raise _bad(p, f"hidden {hidden} needs {n_bytes} bytes of weights; allowed: at most "
                      f"{WEIGHTS_MAX_BYTES}")
    arrays = _read_weights(p, shapes)
    weights, biases = [], []
    for k in range(len(widths) - 1):
        w, b = arrays[f"w{k}"], arrays[f"b{k}"]
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise _bad(p, f"layer {k}: weights must be finite floats")
        weights.append(w)
        biases.append(b)
    return Scorer(weights, biases, activation, float(log_std), meta)
