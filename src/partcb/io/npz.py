"""partcb's own ``.npz`` format (never unpickled) and ``.npy`` single matrices."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import ModelFileError
from .common import CSR_PARTS, FORMAT_KEY, reading, stem, version_array

__all__ = ["read_npy", "read_npz", "write_npz"]


def read_npy(path: Path) -> dict[str, Any]:
    """Read one ``.npy`` matrix (no pickles), named after the file's stem."""
    with reading(path, ".npy file"):
        try:
            A = np.load(path, allow_pickle=False)
        except ValueError as exc:
            if "allow_pickle" in str(exc):
                raise ModelFileError(_pickle_refusal(path, path.name)) from None
            raise
    return {stem(path): A}


def _pickle_refusal(path: Path, key: str) -> str:
    return (
        f"{path}: refusing to load {key!r}, a pickled object array: loading it could run "
        "code from the file (partcb reads .npz/.npy with allow_pickle=False)"
    )


def read_npz(path: Path) -> dict[str, Any]:
    """Read a partcb ``.npz`` (CSR parts reassembled) or a scipy ``save_npz`` file."""
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic not in (b"PK\x03\x04", b"PK\x05\x06"):
        raise ModelFileError(f"{path}: is not a .npz file (not a zip archive)")
    raw: dict[str, Any] = {}
    with reading(path, ".npz file"):
        with np.load(path, allow_pickle=False) as z:
            for key in z.files:
                try:
                    raw[key] = z[key]
                except ValueError as exc:
                    if "allow_pickle" in str(exc):
                        raise ModelFileError(_pickle_refusal(path, key)) from None
                    raise
    # scipy.sparse.save_npz writes one matrix with keys format/shape/data/indices/indptr.
    if "format" in raw and "shape" in raw and "data" in raw and FORMAT_KEY not in raw:
        with reading(path, "scipy sparse .npz file"):
            return {stem(path): sp.load_npz(path)}
    out: dict[str, Any] = {}
    groups: dict[str, dict[str, np.ndarray]] = {}
    for key, val in raw.items():
        base, dot, part = key.rpartition(".")
        if dot and part in CSR_PARTS:
            groups.setdefault(base, {})[part] = val
        elif val.dtype.kind == "U":
            out[key] = str(val) if val.ndim == 0 else [str(s) for s in val.ravel()]
        else:
            out[key] = val
    for base, parts in groups.items():
        missing = [p for p in CSR_PARTS if p not in parts]
        if missing:
            raise ModelFileError(f"{path}: sparse matrix {base!r} lacks {', '.join(missing)}")
        with reading(path, f"sparse matrix {base!r}"):
            shape = tuple(int(s) for s in parts["shape"])
            A = sp.csr_matrix((parts["data"], parts["indices"], parts["indptr"]), shape=shape)
            A.check_format(full_check=True)
        out[base] = A
    return out


def _csr_arrays(name: str, A: sp.spmatrix) -> dict[str, np.ndarray]:
    A = sp.csr_matrix(A)
    A.sort_indices()
    return {
        f"{name}.data": A.data,
        f"{name}.indices": A.indices,
        f"{name}.indptr": A.indptr,
        f"{name}.shape": np.asarray(A.shape, dtype=np.int64),
    }


def write_npz(tmp: Path, variables: Mapping[str, Any], kind: str) -> None:
    """Write variables as a partcb ``.npz`` of kind ``kind`` (model, matrix, rom)."""
    arrays: dict[str, np.ndarray] = {
        FORMAT_KEY: np.asarray(kind),
        "partcb_version": version_array(),
    }
    for key, v in variables.items():
        if sp.issparse(v):
            arrays.update(_csr_arrays(key, v))
        elif isinstance(v, str):
            arrays[key] = np.asarray(v)
        elif isinstance(v, list | tuple):
            arrays[key] = np.asarray([str(s) for s in v], dtype=str)
        else:
            arrays[key] = np.asarray(v)
    for key, a in arrays.items():
        if a.dtype.kind == "O":
            raise ValueError(f"{key} would need a pickle; refusing to write it")
    # A file object, so numpy does not append ".npz" to the temporary name.
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
