"""Recorded per-cycle traces for the golden episodes: what changed, where, and to what.

A golden digest says only *that* an episode changed. A trace says *where*: every cycle of a
golden episode is a set of named fields (``pose``, ``beliefs.mean``, ``reward``, ...); the
fixture (``tests/golden/<name>.npz``) keeps, per field and cycle, a 32-bit fingerprint of its
bytes (dtype and shape included), and for the small fields (at most ``VALUE_LIMIT`` elements)
the values themselves. :func:`compare` walks the cycles in order and reports the first one
where any field differs: the field, and, where the values are kept, the first element that
differs with the recorded and the new value (else the new field's shape and range).

The fixtures are written by the golden test modules themselves (``python -m
tests.test_env_golden --record``); numpy's ``.npz`` is the format (no library keeps
per-field trace diffs of numpy state; ``numpy.testing`` compares one array, not a trace).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["GOLDEN_DIR", "VALUE_LIMIT", "fingerprint", "record", "compare", "flatten"]

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
#: fields with at most this many elements per cycle keep their values in the fixture
VALUE_LIMIT = 48


def fingerprint(a: np.ndarray) -> np.uint32:
    """32 bits of the sha256 of ``a``'s dtype, shape and bytes (enough to locate a change; the
    golden digests, full sha256, stay the guard of bit-exactness)."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(str((a.dtype.str, a.shape)).encode())
    h.update(a.tobytes())
    return np.frombuffer(h.digest()[:4], dtype=np.uint32)[0]


def flatten(value: object, prefix: str = "") -> dict[str, np.ndarray]:
    """Nested dicts of arrays and scalars -> {"a.b.c": array} (keys sorted; scalars become
    0-d arrays; strings and other objects their ``repr`` as a byte array)."""
    out: dict[str, np.ndarray] = {}
    if isinstance(value, Mapping):
        for k in sorted(value, key=str):
            out.update(flatten(value[k], f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(value, np.ndarray):
        out[prefix] = value
    elif isinstance(value, (bool, int, float, np.number, np.bool_)):
        out[prefix] = np.asarray(value)
    else:
        out[prefix] = np.frombuffer(repr(value).encode(), dtype=np.uint8)
    return out


def _stack(cycles: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    names = sorted({k for c in cycles for k in c})
    data: dict[str, np.ndarray] = {}
    for k in names:
        data[f"fp:{k}"] = np.array([fingerprint(c[k]) if k in c else np.uint32(0)
                                    for c in cycles], dtype=np.uint32)
        shapes = {c[k].shape for c in cycles if k in c}
        if (len(shapes) == 1 and all(k in c for c in cycles)
                and int(np.prod(next(iter(shapes)))) <= VALUE_LIMIT
                and all(c[k].dtype.kind in "biuf" for c in cycles)):
            data[f"v:{k}"] = np.stack([np.asarray(c[k]) for c in cycles])
    return data


def record(name: str, cycles: Sequence[Mapping[str, np.ndarray]],
           directory: Path = GOLDEN_DIR) -> Path:
    """Write the trace of one golden episode to ``<directory>/<name>.npz``."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.npz"
    np.savez_compressed(path, **_stack(cycles))
    return path


def compare(name: str, cycles: Sequence[Mapping[str, np.ndarray]],
            directory: Path = GOLDEN_DIR) -> str | None:
    """None when ``cycles`` equals the recorded trace bit for bit, else a message naming the
    first divergent cycle, its field(s) and their values."""
    path = directory / f"{name}.npz"
    if not path.exists():
        return f"no recorded trace {path}"
    with np.load(path) as f:
        want = {k: f[k] for k in f.files}
    got = _stack(cycles)
    want_fields = {k[3:] for k in want if k.startswith("fp:")}
    got_fields = {k[3:] for k in got if k.startswith("fp:")}
    if want_fields != got_fields:
        return (f"{name}: fields differ: new {sorted(got_fields - want_fields)}, "
                f"gone {sorted(want_fields - got_fields)}")
    n_want = len(next(iter(want.values())))
    for t in range(min(n_want, len(cycles))):
        bad = [k for k in sorted(want_fields) if want[f"fp:{k}"][t] != got[f"fp:{k}"][t]]
        if bad:
            return f"{name}: first divergence at cycle {t}: " + "; ".join(
                _describe(k, t, want, cycles[t]) for k in bad[:4]) + (
                f"; and {len(bad) - 4} more fields" if len(bad) > 4 else "")
    if n_want != len(cycles):
        return (f"{name}: the episode now has {len(cycles)} cycles, recorded {n_want} "
                f"(identical up to cycle {min(n_want, len(cycles)) - 1})")
    return None


def _describe(field: str, t: int, want: Mapping[str, np.ndarray],
              cycle: Mapping[str, np.ndarray]) -> str:
    new = np.asarray(cycle.get(field, np.array([])))
    key = f"v:{field}"
    if key in want:
        old = want[key][t]
        if old.shape == new.shape and old.dtype == new.dtype:
            diff = np.argwhere(~((old == new) | (np.isnan(old) & np.isnan(new)))
                               if old.dtype.kind == "f" else old != new)
            if len(diff):
                i = tuple(int(x) for x in diff[0])
                return (f"{field}{list(i)} recorded {old[i].item()!r}, now {new[i].item()!r} "
                        f"({len(diff)} of {old.size} elements differ)")
        return f"{field} recorded {old.dtype}{old.shape}, now {new.dtype}{new.shape}"
    finite = new[np.isfinite(new)] if new.dtype.kind == "f" else new
    span = (f", now in [{finite.min().item()!r}, {finite.max().item()!r}]" if finite.size
            and new.dtype.kind in "biuf" else "")
    return f"{field} ({new.dtype}{new.shape}, fingerprint only){span}"
