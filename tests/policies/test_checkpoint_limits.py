"""Hostile checkpoints: every crafted weights.npz / meta.json is refused fast, with a ValueError
naming the path, before any large allocation (sizes are checked from the headers)."""

from __future__ import annotations

import json
import time
import tracemalloc
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from numpy.lib import format as npy

from iknap_policies.learned.checkpoint import (
    META_MAX_BYTES,
    Scorer,
    load_checkpoint,
    save_checkpoint,
)
from iknap_policies.learned.features import N_FEATURES

#: the most a refused load may allocate (the good checkpoint's arrays are ~1 KB)
PEAK_LIMIT = 4 << 20


def _good(folder: Path) -> Path:
    rng = np.random.default_rng(0)
    widths = [N_FEATURES, 8, 4, 1]
    scorer = Scorer([rng.normal(size=(widths[k], widths[k + 1])) for k in range(3)],
                    [rng.normal(size=widths[k + 1]) for k in range(3)], "tanh", -0.7)
    return save_checkpoint(folder, scorer, "ppo")


def _arrays(ck: Path) -> dict[str, np.ndarray]:
    with np.load(ck / "weights.npz") as data:
        return {k: data[k] for k in data.files}


def _npy_header(shape: tuple[int, ...], dtype: str = "<f8") -> bytes:
    import io

    buf = io.BytesIO()
    npy.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue()  # the magic string, then the header


def _write_zip(ck: Path, entries: dict[str, bytes],
               compression: int = zipfile.ZIP_STORED) -> None:
    with zipfile.ZipFile(ck / "weights.npz", "w", compression) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)


def _huge_shape(ck: Path) -> None:
    """A 1 KB file whose w0 header claims 10**11 float64 (745 GiB)."""
    entries = {f"{k}.npy": npy_bytes for k, npy_bytes in _npy_entries(ck).items()}
    entries["w0.npy"] = _npy_header((10**11,)) + b"\0" * 64
    _write_zip(ck, entries)


def _npy_entries(ck: Path) -> dict[str, bytes]:
    import io

    out = {}
    for name, arr in _arrays(ck).items():
        buf = io.BytesIO()
        np.save(buf, arr)
        out[name] = buf.getvalue()
    return out


def _deep_json(ck: Path) -> None:
    (ck / "meta.json").write_text("[" * 100_000 + "]" * 100_000)


def _deep_json_inside(ck: Path) -> None:
    meta = json.loads((ck / "meta.json").read_text())
    text = json.dumps(meta)
    (ck / "meta.json").write_text(text[:-1] + ', "training": ' + "[" * 5000 + "]" * 5000 + "}")


def _json_levels(depth: int) -> Callable[[Path], None]:
    def craft(ck: Path) -> None:
        meta = json.loads((ck / "meta.json").read_text())
        nested: object = 0
        for _ in range(depth - 1):
            nested = [nested]
        (ck / "meta.json").write_text(json.dumps({**meta, "training": nested}))
    return craft


def _big_json(ck: Path) -> None:
    meta = json.loads((ck / "meta.json").read_text())
    meta["training"] = {"note": "x" * (META_MAX_BYTES + 10)}
    (ck / "meta.json").write_text(json.dumps(meta))


def _long_int(ck: Path) -> None:
    (ck / "meta.json").write_text('{"format": ' + "9" * 100_000 + "}")


def _huge_hidden(ck: Path) -> None:
    meta = json.loads((ck / "meta.json").read_text())
    (ck / "meta.json").write_text(json.dumps({**meta, "hidden": [4096] * 16}))


def _extra_name(ck: Path) -> None:
    """An unexpected 16 MiB array (deflated to ~16 KB) beside the right ones."""
    entries = _npy_entries(ck)
    entries["extra"] = _npy_header((2 << 20,)) + bytes(16 << 20)
    _write_zip(ck, {f"{k}.npy": v for k, v in entries.items()}, zipfile.ZIP_DEFLATED)


def _zip_bomb(size: int) -> Callable[[Path], None]:
    def craft(ck: Path) -> None:
        """w0.npy inflates to ``size`` bytes of zeros (a deflate stream of ~size/1000)."""
        entries = _npy_entries(ck)
        entries["w0"] = _npy_header((N_FEATURES, 8)) + bytes(size)
        _write_zip(ck, {f"{k}.npy": v for k, v in entries.items()}, zipfile.ZIP_DEFLATED)
    return craft


def _lying_bomb(ck: Path) -> None:
    """w0.npy inflates to 64 MiB, but the zip's size fields claim the 1,088 bytes that
    meta.json implies: reading stops there (and the CRC no longer matches)."""
    import struct

    entries = _npy_entries(ck)
    entries["w0"] = entries["w0"] + bytes(64 << 20)
    _write_zip(ck, {f"{k}.npy": v for k, v in entries.items()}, zipfile.ZIP_DEFLATED)
    data = bytearray((ck / "weights.npz").read_bytes())
    with zipfile.ZipFile(ck / "weights.npz") as zf:
        info = zf.getinfo("w0.npy")
    true_size = struct.pack("<I", info.file_size)
    claimed = struct.pack("<I", len(entries["w0"]) - (64 << 20))
    lfh = info.header_offset
    assert data[lfh + 22:lfh + 26] == true_size
    data[lfh + 22:lfh + 26] = claimed
    cdh = data.index(b"PK\x01\x02")  # the central directory, w0.npy first
    assert data[cdh + 46:cdh + 52] == b"w0.npy"
    assert data[cdh + 24:cdh + 28] == true_size
    data[cdh + 24:cdh + 28] = claimed
    (ck / "weights.npz").write_bytes(bytes(data))


def _log_std(value: float) -> Callable[[Path], None]:
    def craft(ck: Path) -> None:
        meta = json.loads((ck / "meta.json").read_text())
        (ck / "meta.json").write_text(json.dumps({**meta, "log_std": value}))
    return craft


def _truncated(ck: Path) -> None:
    data = (ck / "weights.npz").read_bytes()
    (ck / "weights.npz").write_bytes(data[: len(data) // 2])


def _truncated_entry(ck: Path) -> None:
    """A well-formed zip whose w1.npy holds half its data."""
    entries = _npy_entries(ck)
    entries["w1"] = entries["w1"][: -40]
    _write_zip(ck, {f"{k}.npy": v for k, v in entries.items()})


def _long_header(ck: Path) -> None:
    """A version-2 .npy header claiming 100 KB (numpy would read all of it first)."""
    import struct

    entries = _npy_entries(ck)
    entries["w0"] = b"\x93NUMPY\x02\x00" + struct.pack("<I", 100_000) + b" " * 100_000
    _write_zip(ck, {f"{k}.npy": v for k, v in entries.items()}, zipfile.ZIP_DEFLATED)


def _object_dtype(ck: Path) -> None:
    entries = _npy_entries(ck)
    entries["b0"] = _npy_header((8,), "|O") + b"\x80\x04N."
    _write_zip(ck, {f"{k}.npy": v for k, v in entries.items()})


def _duplicate_name(ck: Path) -> None:
    entries = _npy_entries(ck)
    with zipfile.ZipFile(ck / "weights.npz", "w") as zf:
        for k, v in entries.items():
            zf.writestr(f"{k}.npy", v)
        with pytest.warns(UserWarning, match="Duplicate name"):
            zf.writestr("w0.npy", entries["w0"])


def _bzip2(ck: Path) -> None:
    _write_zip(ck, {f"{k}.npy": v for k, v in _npy_entries(ck).items()}, zipfile.ZIP_BZIP2)


CRAFTED = {
    "huge claimed shape": (_huge_shape, r"layer 0: w0.npy has shape \(100000000000,\)"),
    "deep JSON": (_deep_json, "nests deeper than 32 levels"),
    "deep JSON inside the training record": (_deep_json_inside, "nests deeper"),
    "JSON 40 levels deep": (_json_levels(40), "nests deeper than 32 levels"),
    "meta.json over the size cap": (_big_json, "larger than"),
    "an integer of 100,000 digits": (_long_int, "not valid JSON"),
    "hidden widths beyond the cap": (_huge_hidden, "bytes of weights; allowed"),
    "extra array names": (_extra_name, r"unexpected arrays \['extra'\]"),
    "zip bomb (32 MiB in 32 KB)": (_zip_bomb(32 << 20), "w0.npy claims 33554560 bytes "
                                   "uncompressed; its header and meta.json imply 1088"),
    "zip bomb (96 MiB in 94 KB)": (_zip_bomb(96 << 20), "the file has .* bytes; the "
                                     "architecture in meta.json needs at most 1352 bytes"),
    "zip bomb with lying sizes": (_lying_bomb, "BadZipFile: Bad CRC-32 for file 'w0.npy'"),
    "log_std = 1000": (_log_std(1000.0), r"log_std must be a finite number in \[-20.0, 2.0\]"),
    "log_std = -1e9": (_log_std(-1e9), "log_std"),
    "log_std = NaN": (_log_std(float("nan")), "log_std"),
    "log_std = true": (_log_std(True), "log_std"),
    "truncated file": (_truncated, "cannot be read without unpickling: BadZipFile"),
    "truncated entry": (_truncated_entry, "w1.npy claims 344 bytes uncompressed; its header "
                        "and meta.json imply 384"),
    "header of 100 KB": (_long_header, "w0.npy has a 100000-byte header; allowed: at most"),
    "object dtype": (_object_dtype, "dtype object"),
    "duplicate name": (_duplicate_name, "once"),
    "bzip2 compression": (_bzip2, "compression 12"),
}


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_crafted_checkpoint_is_refused_fast_without_large_allocation(
        case: str, tmp_path: Path) -> None:
    craft, message = CRAFTED[case]
    ck = _good(tmp_path / "ck")
    load_checkpoint(ck, "ppo")  # the untouched checkpoint loads
    craft(ck)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(ValueError, match=message) as exc:
            load_checkpoint(ck, "ppo")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    elapsed = time.perf_counter() - t0
    assert str(ck) in str(exc.value)
    assert peak < PEAK_LIMIT, f"{case}: {peak} bytes allocated while refusing it"
    assert elapsed < 1.0, f"{case}: {elapsed:.2f} s to refuse it"


def test_float32_and_fortran_order_weights_load(tmp_path: Path) -> None:
    ck = _good(tmp_path / "ck")
    want = load_checkpoint(ck, "ppo")
    arrays = _arrays(ck)
    np.savez_compressed(ck / "weights.npz", **{k: np.asfortranarray(v) for k, v in
                                               arrays.items()})
    back = load_checkpoint(ck, "ppo")
    for a, b in zip(want.weights, back.weights, strict=True):
        np.testing.assert_array_equal(a, b)
    np.savez(ck / "weights.npz", **{k: v.astype(np.float32) for k, v in arrays.items()})
    back = load_checkpoint(ck, "ppo")
    assert all(w.dtype == np.float64 for w in back.weights)
    np.testing.assert_allclose(back.weights[0], want.weights[0], rtol=1e-6)


def test_missing_array_is_named(tmp_path: Path) -> None:
    ck = _good(tmp_path / "ck")
    arrays = _arrays(ck)
    del arrays["b2"]
    np.savez(ck / "weights.npz", **arrays)
    with pytest.raises(ValueError, match=r"layer 2: b2 is missing from weights.npz"):
        load_checkpoint(ck, "ppo")
