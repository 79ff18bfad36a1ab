"""MATLAB files: v4/v5 (scipy) and v7.3 (HDF5, h5py), read and written."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import ModelFileError, require
from .common import reading, why

__all__ = ["read_mat", "write_mat5", "write_mat73"]


def _mat_version(path: Path) -> int:
    """1 for MATLAB v4/v5/v7 files scipy reads, 2 for v7.3 (HDF5)."""
    from scipy.io.matlab import matfile_version

    try:
        major, _ = matfile_version(str(path))
    except Exception as exc:  # noqa: BLE001 - scipy raises several types on non-MAT data
        # An HDF5 file without MATLAB's 128-byte header is still readable as v7.3.
        with open(path, "rb") as f:
            head = f.read(8)
            f.seek(512)
            head512 = f.read(8)
        if b"\x89HDF\r\n\x1a\n" in (head, head512):
            return 2
        raise ModelFileError(f"{path}: is not a MATLAB .mat file ({why(exc)})") from None
    return 2 if major == 2 else 1


def _mat5_value(v: Any) -> Any:
    if sp.issparse(v):
        return v
    if not isinstance(v, np.ndarray):
        return v
    if v.dtype.kind == "U":  # char array, one string per row
        rows = [str(s).rstrip() for s in v.ravel()]
        return rows[0] if len(rows) == 1 else rows
    if v.dtype.kind == "O":  # cell array: MATLAB's column-major order
        return [_mat5_value(c) for c in v.ravel(order="F")]
    if v.dtype.kind == "V":  # struct: not a model variable
        return None
    return v


def read_mat(path: Path) -> dict[str, Any]:
    """Read the variables of a MATLAB v4/v5/v7 or v7.3 (HDF5) file."""
    if _mat_version(path) == 2:
        return _read_mat73(path)
    import scipy.io as sio

    with reading(path, "MATLAB file"):
        raw = sio.loadmat(str(path), squeeze_me=False, chars_as_strings=True)
    out = {}
    for key, val in raw.items():
        if key.startswith("__"):
            continue
        with reading(path, f"variable {key!r}"):
            v = _mat5_value(val)
        if v is not None:
            out[key] = v
    return out


def _h5_attr(obj, name: str) -> Any:
    val = obj.attrs.get(name)
    if isinstance(val, bytes | np.bytes_):
        return val.decode("ascii", "replace")
    return val


def _h5_value(f, obj) -> Any:
    """One MATLAB v7.3 variable as a numpy/scipy value (MATLAB stores arrays transposed)."""
    h5py = require("h5py", "hdf5", "MATLAB v7.3 (HDF5) files")
    mclass = _h5_attr(obj, "MATLAB_class")
    if isinstance(obj, h5py.Group):
        if "MATLAB_sparse" not in obj.attrs:
            return None  # struct or object: not a model variable
        n_rows = int(obj.attrs["MATLAB_sparse"])
        jc = np.asarray(obj["jc"], dtype=np.int64).ravel()
        ir = np.asarray(obj["ir"], dtype=np.int64).ravel() if "ir" in obj else np.zeros(0, int)
        if "data" in obj:
            data = np.asarray(obj["data"]).ravel()
            if data.dtype.names and "real" in data.dtype.names:
                data = data["real"] + 1j * data["imag"]
        else:
            data = np.zeros(0)
        A = sp.csc_matrix((data, ir, jc), shape=(n_rows, jc.size - 1))
        A.check_format(full_check=True)
        return A
    if obj.attrs.get("MATLAB_empty", 0):
        shape = tuple(int(s) for s in np.asarray(obj).ravel()[::-1])
        return np.zeros(shape if len(shape) >= 2 else (0, 0))
    data = np.asarray(obj)
    if mclass == "char":
        chars = data.T.reshape(data.shape[-1], -1) if data.ndim == 2 else data.reshape(1, -1)
        rows = ["".join(chr(c) for c in row).rstrip() for row in chars]
        return rows[0] if len(rows) == 1 else rows
    if mclass == "cell":
        refs = data.T.ravel(order="F")
        return [_h5_value(f, f[r]) for r in refs]
    if data.dtype.names and "real" in data.dtype.names:
        data = data["real"] + 1j * data["imag"]
    return data.T


def _read_mat73(path: Path) -> dict[str, Any]:
    h5py = require("h5py", "hdf5", "MATLAB v7.3 (HDF5) files")
    out: dict[str, Any] = {}
    with reading(path, "MATLAB v7.3 (HDF5) file"):
        with h5py.File(path, "r") as f:
            for key in f:
                if key.startswith("#"):  # "#refs#", "#subsystem#": MATLAB's internals
                    continue
                v = _h5_value(f, f[key])
                if v is not None:
                    out[key] = v
    return out


def _mat_value(v: Any) -> Any:
    if isinstance(v, list | tuple):
        return np.asarray([str(s) for s in v], dtype=str) if len(v) else np.zeros((0, 0))
    if isinstance(v, np.ndarray) and v.ndim == 1:
        return v[:, None]  # MATLAB vectors are columns
    return v


def write_mat5(tmp: Path, variables: Mapping[str, Any]) -> None:
    """Write variables as a MATLAB v5 file (vectors as columns, text as char)."""
    import scipy.io as sio

    data = {k: _mat_value(v) for k, v in variables.items()}
    with open(tmp, "wb") as f:
        sio.savemat(f, data, format="5", do_compression=True, oned_as="column")


_MAT73_HEADER = "MATLAB 7.3 MAT-file, Platform: partcb, Created by: partcb HDF5 schema 1.00 ."


_MATLAB_CLASS = {"f": "double", "b": "logical", "i": "int64", "u": "uint64"}


def _h5_write(f, key: str, v: Any) -> None:
    """Write one variable as MATLAB v7.3 stores it (arrays transposed, class attributes)."""
    cls = lambda s: np.bytes_(s)  # MATLAB wants fixed-length ASCII attributes
    if sp.issparse(v):
        A = sp.csc_matrix(v, dtype=float)
        A.sort_indices()
        g = f.create_group(key)
        g.attrs["MATLAB_class"] = cls("double")
        g.attrs["MATLAB_sparse"] = np.uint64(A.shape[0])
        g.create_dataset("data", data=A.data)
        g.create_dataset("ir", data=A.indices.astype(np.uint64))
        g.create_dataset("jc", data=A.indptr.astype(np.uint64))
        return
    if isinstance(v, str):
        v = [v]
    if isinstance(v, list | tuple):
        width = max((len(s) for s in v), default=0)
        chars = np.array([[ord(c) for c in s.ljust(width)] for s in v], dtype=np.uint16).reshape(
            len(v), width
        )
        if chars.size == 0:
            d = f.create_dataset(key, data=np.asarray([0, 0], dtype=np.uint64))
            d.attrs["MATLAB_empty"] = np.uint8(1)
        else:
            d = f.create_dataset(key, data=chars.T)
            d.attrs["MATLAB_int_decode"] = np.int32(2)
        d.attrs["MATLAB_class"] = cls("char")
        return
    a = np.asarray(v)
    if a.ndim < 2:
        a = a.reshape(-1, 1)
    mclass = _MATLAB_CLASS[a.dtype.kind]
    if mclass == "double":
        a = a.astype(float)
    elif mclass == "logical":
        a = a.astype(np.uint8)
    if a.size == 0:
        d = f.create_dataset(key, data=np.asarray(a.shape[::-1], dtype=np.uint64))
        d.attrs["MATLAB_empty"] = np.uint8(1)
    else:
        d = f.create_dataset(key, data=a.T)
    d.attrs["MATLAB_class"] = cls(mclass)


def write_mat73(tmp: Path, variables: Mapping[str, Any]) -> None:
    """Write variables as a MATLAB v7.3 (HDF5) file with MATLAB's header."""
    h5py = require("h5py", "hdf5", "MATLAB v7.3 (HDF5) files")
    with h5py.File(tmp, "w", userblock_size=512) as f:
        for key, v in variables.items():
            _h5_write(f, key, v)
    # MATLAB recognises a v7.3 file by this 128-byte text header in the user block.
    head = _MAT73_HEADER.ljust(116).encode("ascii") + b"\x00" * 8 + b"\x00\x02IM"
    with open(tmp, "r+b") as f:
        f.write(head)
