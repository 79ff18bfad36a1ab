"""Model and reduced-model files: one reader dispatch by extension, writers for round trips.

Supported model formats (reading; writing where noted):

===============  ===============================================  =========================
extension        contents                                         library
===============  ===============================================  =========================
``.mtx``,        one matrix (Matrix Market), so a model is a      scipy (read, write)
``.mtx.gz``      set of files: ``stiffness=``, ``mass=``, ...
``.npy``         one dense matrix                                 numpy (read)
``.npz``         partcb's own model and ROM format: sparse        numpy (read, write)
                 matrices as CSR arrays, labels as plain arrays;
                 never unpickled
``.mat``         MATLAB v4/v5 and v7.3 (HDF5) with variables      scipy, h5py (read, write)
                 ``K, M`` and optional ``C, B0, S1, S2``,
                 ``dof_nodes``, ``dof_dirs``
``.op4``         Nastran OP4, ASCII or binary: ``KAA, MAA``       pyyeti (read, write)
                 (or ``K/M``, ``KFF/MFF``, ``KGG/MGG``), optional
                 ``BAA`` (viscous damping), ``B0``
``.full``        ANSYS MAPDL full file: K and M with the DOF      ansys-mapdl-reader (read)
                 map; constrained DOF dropped
===============  ===============================================  =========================

Every failure to read a file (missing, truncated, corrupt, wrong contents) raises
`ModelFileError`, one line naming the file. Matrix checks (size, symmetry, finite
values) are `StructuralModel`'s; their `ModelError` is re-raised with the file name.
Writers go through a temporary file in the target folder and ``os.replace``, so a
failed write never leaves a partial output file behind.
"""

from __future__ import annotations

import gzip
import json
import os
import secrets
import struct
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from .model import ModelError, PartcbError, StructuralModel

__all__ = [
    "ModelFileError",
    "MissingExtraError",
    "RomFile",
    "load_model",
    "read_matrix",
    "save_model",
    "save_matrix",
    "save_rom",
    "load_rom",
    "MODEL_EXTENSIONS",
]


class ModelFileError(PartcbError, ValueError):
    """A model or ROM file is missing, malformed, truncated or does not hold what is needed."""


class MissingExtraError(PartcbError, ImportError):
    """An optional dependency needed for a file format is not installed."""


#: File extensions `load_model` understands.
MODEL_EXTENSIONS = (".mtx", ".mtx.gz", ".npy", ".npz", ".mat", ".op4", ".full")

# Formats that hold exactly one matrix (a model is then given as several files).
_SINGLE_MATRIX = (".mtx", ".mtx.gz", ".npy")

# Variable names each model matrix is looked up under, case-insensitively, in order
# of preference (Nastran: a-set before f-set before g-set; BAA is viscous damping).
_ROLE_NAMES: dict[str, tuple[str, ...]] = {
    "K": ("K", "KAA", "KFF", "KGG"),
    "M": ("M", "MAA", "MFF", "MGG"),
    "C": ("C", "BAA", "BFF", "BGG"),
    "B0": ("B0",),
    "S1": ("S1",),
    "S2": ("S2",),
}
_ROLE_WORDS = {
    "K": "stiffness",
    "M": "mass",
    "C": "damping",
    "B0": "input",
    "S1": "displacement-sensor",
    "S2": "velocity-sensor",
}

# partcb's own .npz layout: a marker, and "NAME.data/.indices/.indptr/.shape" per sparse matrix.
_FORMAT_KEY = "partcb_format"
_CSR_PARTS = ("data", "indices", "indptr", "shape")

# ANSYS DOF reference numbers (fdfull.inc) -> partcb direction names (rotations as RX..RZ,
# the names `partcb.model.DIRECTIONS` uses); other physics keep ANSYS's names.
_ANSYS_DOF = {1: "UX", 2: "UY", 3: "UZ", 4: "RX", 5: "RY", 6: "RZ", 7: "AX", 8: "AY", 9: "AZ"}
_ANSYS_DOF.update({10: "VX", 11: "VY", 12: "VZ", 16: "WARP", 19: "PRES", 20: "TEMP"})

_EXTRAS = {
    "h5py": ("hdf5", "MATLAB v7.3 (HDF5) files"),
    "pyyeti": ("nastran", "Nastran OP4 files"),
    "ansys.mapdl.reader": ("ansys", "ANSYS .full files"),
    "control": ("control", "python-control state-space models"),
}


# ------------------------------------------------------------------------ helpers
def _extension(path: Path) -> str:
    name = path.name.lower()
    return ".mtx.gz" if name.endswith(".mtx.gz") else path.suffix.lower()


def _stem(path: Path) -> str:
    name = path.name
    return name[: -len(".mtx.gz")] if name.lower().endswith(".mtx.gz") else path.stem


def _import(module: str):
    """Import an optional dependency or say which extra to install."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        extra, what = _EXTRAS[module]
        raise MissingExtraError(
            f"{what} need the optional package {module.split('.')[0]}: pip install partcb[{extra}]"
        ) from None


def _why(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    msg = msg if len(msg) <= 160 else msg[:157] + "..."
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


@contextmanager
def _reading(path: Path, what: str) -> Iterator[None]:
    """Turn any library failure while reading ``path`` into one `ModelFileError` line."""
    try:
        yield
    except PartcbError:
        raise
    except Exception as exc:  # noqa: BLE001 - a corrupt file can make a library raise anything
        raise ModelFileError(f"{path}: cannot read {what} ({_why(exc)})") from exc


def _existing(path: str | os.PathLike) -> Path:
    p = Path(path).expanduser()
    if p.is_dir():
        raise ModelFileError(f"{p}: is a folder, not a file")
    if not p.is_file():
        raise ModelFileError(f"{p}: no such file")
    return p


def _as_matrix(value: Any, path: Path, var: str) -> sp.csr_matrix:
    """A real sparse or dense 2-D numeric value as CSR, or a `ModelFileError`."""
    if sp.issparse(value):
        kind = value.dtype.kind
    else:
        value = np.asarray(value)
        kind = value.dtype.kind
        if kind in "biuf" and value.ndim == 1:
            value = value[:, None]
        if kind in "biuf" and value.ndim != 2:
            raise ModelFileError(f"{path}: {var} has {value.ndim} dimensions, expected a matrix")
    if kind == "c":
        raise ModelFileError(f"{path}: {var} is complex; partcb needs real matrices")
    if kind not in "biuf":
        raise ModelFileError(f"{path}: {var} is not a numeric matrix (it holds {kind!r} data)")
    return sp.csr_matrix(value, dtype=float)


def _casefold_lookup(contents: Mapping[str, Any], path: Path) -> dict[str, str]:
    lookup: dict[str, str] = {}
    for key in contents:
        up = key.upper()
        if up in lookup:
            raise ModelFileError(
                f"{path}: variables {lookup[up]!r} and {key!r} differ only in case; "
                "rename one so the choice is not ambiguous"
            )
        lookup[up] = key
    return lookup


# Variables that label a model rather than being one of its matrices.
_LABEL_NAMES = {"DOF_NODES", "DOF_DIRS", "NODE_IDS", "NODE_COORDS", "NAME", "PARTCB_VERSION"}


def _matrix_names(contents: Mapping[str, Any]) -> list[str]:
    """Names of the variables that can be matrices (labels and text left out), sorted."""
    return sorted(
        k
        for k, v in contents.items()
        if k.upper() not in _LABEL_NAMES
        and (sp.issparse(v) or (isinstance(v, np.ndarray) and v.dtype.kind in "biufc"))
    )


def _pick(contents: Mapping[str, Any], names: Sequence[str], path: Path) -> str | None:
    lookup = _casefold_lookup(contents, path)
    for n in names:
        if n.upper() in lookup:
            return lookup[n.upper()]
    return None


def _found(contents: Mapping[str, Any]) -> str:
    return ", ".join(_matrix_names(contents)) or "no matrices"


# ------------------------------------------------------------------------ readers
# Every reader has the same signature, reader(path) -> {variable name: value}, with values
# numpy arrays, scipy sparse matrices, str or lists of str. Single-matrix formats use the
# file's stem as the only name.
def _read_mtx(path: Path) -> dict[str, Any]:
    import scipy.io as sio

    with _reading(path, "Matrix Market file"):
        if _extension(path) == ".mtx.gz":
            with gzip.open(path, "rb") as f:
                A = sio.mmread(f)
        else:
            A = sio.mmread(str(path))
    return {_stem(path): A}


def _read_npy(path: Path) -> dict[str, Any]:
    with _reading(path, ".npy file"):
        try:
            A = np.load(path, allow_pickle=False)
        except ValueError as exc:
            if "allow_pickle" in str(exc):
                raise ModelFileError(_pickle_refusal(path, path.name)) from None
            raise
    return {_stem(path): A}


def _pickle_refusal(path: Path, key: str) -> str:
    return (
        f"{path}: refusing to load {key!r}, a pickled object array: loading it could run "
        "code from the file (partcb reads .npz/.npy with allow_pickle=False)"
    )


def _read_npz(path: Path) -> dict[str, Any]:
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic not in (b"PK\x03\x04", b"PK\x05\x06"):
        raise ModelFileError(f"{path}: is not a .npz file (not a zip archive)")
    raw: dict[str, Any] = {}
    with _reading(path, ".npz file"):
        with np.load(path, allow_pickle=False) as z:
            for key in z.files:
                try:
                    raw[key] = z[key]
                except ValueError as exc:
                    if "allow_pickle" in str(exc):
                        raise ModelFileError(_pickle_refusal(path, key)) from None
                    raise
    # scipy.sparse.save_npz writes one matrix with keys format/shape/data/indices/indptr.
    if "format" in raw and "shape" in raw and "data" in raw and _FORMAT_KEY not in raw:
        with _reading(path, "scipy sparse .npz file"):
            return {_stem(path): sp.load_npz(path)}
    out: dict[str, Any] = {}
    groups: dict[str, dict[str, np.ndarray]] = {}
    for key, val in raw.items():
        base, dot, part = key.rpartition(".")
        if dot and part in _CSR_PARTS:
            groups.setdefault(base, {})[part] = val
        elif val.dtype.kind == "U":
            out[key] = str(val) if val.ndim == 0 else [str(s) for s in val.ravel()]
        else:
            out[key] = val
    for base, parts in groups.items():
        missing = [p for p in _CSR_PARTS if p not in parts]
        if missing:
            raise ModelFileError(f"{path}: sparse matrix {base!r} lacks {', '.join(missing)}")
        with _reading(path, f"sparse matrix {base!r}"):
            shape = tuple(int(s) for s in parts["shape"])
            A = sp.csr_matrix((parts["data"], parts["indices"], parts["indptr"]), shape=shape)
            A.check_format(full_check=True)
        out[base] = A
    return out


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
        raise ModelFileError(f"{path}: is not a MATLAB .mat file ({_why(exc)})") from None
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


def _read_mat(path: Path) -> dict[str, Any]:
    if _mat_version(path) == 2:
        return _read_mat73(path)
    import scipy.io as sio

    with _reading(path, "MATLAB file"):
        raw = sio.loadmat(str(path), squeeze_me=False, chars_as_strings=True)
    out = {}
    for key, val in raw.items():
        if key.startswith("__"):
            continue
        with _reading(path, f"variable {key!r}"):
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
    h5py = _import("h5py")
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
    h5py = _import("h5py")
    out: dict[str, Any] = {}
    with _reading(path, "MATLAB v7.3 (HDF5) file"):
        with h5py.File(path, "r") as f:
            for key in f:
                if key.startswith("#"):  # "#refs#", "#subsystem#": MATLAB's internals
                    continue
                v = _h5_value(f, f[key])
                if v is not None:
                    out[key] = v
    return out


def _read_op4(path: Path) -> dict[str, Any]:
    _import("pyyeti")
    from pyyeti.nastran import op4

    with _reading(path, "Nastran OP4 file"), warnings.catch_warnings():
        # pyyeti only warns on a file cut short after a complete matrix: that is an error here.
        warnings.filterwarnings("error", message="Premature end-of-file")
        # sparse=None keeps each matrix as it was written (dense or sparse), so a large
        # sparse KAA never becomes dense here.
        raw = op4.read(str(path), sparse=None)
    if not raw:
        raise ModelFileError(f"{path}: the OP4 file holds no matrices")
    return {k.upper(): v for k, v in raw.items()}


def _ansys_records(path: Path, endian: str, ptr_end: int) -> dict[int, int]:
    """Walk the Fortran-style records of an ANSYS binary file: {start word: length}.

    The library's compiled reader aborts or segfaults on a truncated file, so the record
    chain (``[n][flags][n words][n]``) is checked from the start to the end pointer first.
    """
    size_words = path.stat().st_size // 4
    if ptr_end <= 0 or ptr_end > size_words:
        raise ModelFileError(
            f"{path}: truncated ANSYS file ({path.stat().st_size} bytes, the header says "
            f"{4 * ptr_end})"
        )
    records: dict[int, int] = {}
    fmt = endian + "i"
    with open(path, "rb") as f:
        pos = 0
        while pos < ptr_end:
            f.seek(4 * pos)
            (n,) = struct.unpack(fmt, f.read(4))
            if n < 0 or pos + n + 3 > ptr_end:
                raise ModelFileError(f"{path}: corrupt ANSYS record at byte {4 * pos}")
            f.seek(4 * (pos + 2 + n))
            (trail,) = struct.unpack(fmt, f.read(4))
            if trail != n:
                raise ModelFileError(f"{path}: corrupt ANSYS record at byte {4 * pos}")
            records[pos] = n
            pos += n + 3
    return records


def _read_full(path: Path) -> dict[str, Any]:
    reader = _import("ansys.mapdl.reader")
    from ansys.mapdl.reader.common import read_table

    with _reading(path, "ANSYS file"):
        full = reader.read_binary(str(path))
    if type(full).__name__ != "FullFile":
        raise ModelFileError(f"{path}: is an ANSYS {type(full).__name__}, not a .full file")
    with _reading(path, "ANSYS .full file"):
        header = full._header
        endian = full._standard_header["endian"]
        records = _ansys_records(path, endian, int(header["ptrEND"]))
        for ptr in ("ptrSTF", "ptrMAS", "ptrDOF"):
            if int(header[ptr]) and int(header[ptr]) not in records:
                raise ModelFileError(f"{path}: corrupt .full header ({ptr} points nowhere)")
        if not int(header["ptrMAS"]):
            raise ModelFileError(f"{path}: the .full file holds no mass matrix")
        with open(path, "rb") as f:  # records 1-2 are headers, record 3 the DOF codes
            read_table(f, skip=True)
            read_table(f, skip=True)
            codes = [int(c) for c in read_table(f)]
        dof_ref, K, M = full.load_km(sort=True)
        constrained = {(int(n), int(d)) for n, d in full.const}
    names = [_ANSYS_DOF.get(c, f"DOF{c}") for c in codes]
    nodes = np.asarray(dof_ref[:, 0], dtype=np.int64)
    idx = np.asarray(dof_ref[:, 1], dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= len(names)):
        raise ModelFileError(f"{path}: DOF index out of range in the .full file's DOF map")
    # Constrained DOF have empty rows and columns in load_km's output: drop them.
    keep = np.array([(int(n), int(d)) not in constrained for n, d in zip(nodes, idx, strict=True)])
    keep_idx = np.flatnonzero(keep)
    out: dict[str, Any] = {}
    for key, A in (("K", K), ("M", M)):
        A = sp.csr_matrix(A)[keep_idx][:, keep_idx]
        out[key] = _symmetrise_triangle(A)
    out["dof_nodes"] = nodes[keep_idx]
    out["dof_dirs"] = [names[i] for i in idx[keep_idx]]
    return out


def _symmetrise_triangle(A: sp.csr_matrix) -> sp.csr_matrix:
    """Full symmetric matrix from one stored triangle (``U + U' - diag(U)``).

    A matrix with both triangles stored is returned as it is.
    """
    upper, lower = sp.triu(A, 1), sp.tril(A, -1)
    if lower.nnz == 0:
        return sp.csr_matrix(A + upper.T)
    if upper.nnz == 0:
        return sp.csr_matrix(A + lower.T)
    return A


_READERS = {
    ".mtx": _read_mtx,
    ".mtx.gz": _read_mtx,
    ".npy": _read_npy,
    ".npz": _read_npz,
    ".mat": _read_mat,
    ".op4": _read_op4,
    ".full": _read_full,
}


def _read(path: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    p = Path(path).expanduser()
    ext = _extension(p)
    if ext not in _READERS:
        raise ModelFileError(
            f"{p}: unknown file type {ext or '(no extension)'!r}; "
            f"expected one of {', '.join(MODEL_EXTENSIONS)}"
        )
    p = _existing(p)
    return p, _READERS[ext](p)


def read_matrix(path: str | os.PathLike, name: str | Sequence[str] | None = None) -> sp.csr_matrix:
    """Read one matrix from a file, dispatching on the extension.

    Parameters
    ----------
    path : str or path-like
        A ``.mtx``, ``.mtx.gz`` or ``.npy`` file (one matrix), or a ``.mat``, ``.npz``,
        ``.op4`` or ``.full`` file holding named matrices.
    name : str or sequence of str, optional
        Variable name (case-insensitive), or names to try in order, in multi-matrix
        files. Not needed when the file holds a single matrix; ignored for one-matrix
        formats.

    Returns
    -------
    scipy.sparse.csr_matrix
        The matrix, as float.

    Raises
    ------
    ModelFileError
        The file is missing, unreadable, or holds no such (or no unique) matrix.
    """
    p, contents = _read(path)
    key = _matrix_key(p, contents, name)
    return _as_matrix(contents[key], p, key)


def _matrix_key(path: Path, contents: Mapping[str, Any], name: str | Sequence[str] | None) -> str:
    if _extension(path) in _SINGLE_MATRIX:
        return next(iter(contents))
    if name is not None:
        names = [name] if isinstance(name, str) else list(name)
        key = _pick(contents, names, path)
        if key is None:
            raise ModelFileError(
                f"{path}: no matrix named {' or '.join(names)} (found: {_found(contents)})"
            )
        return key
    matrices = _matrix_names(contents)
    if len(matrices) != 1:
        raise ModelFileError(
            f"{path}: holds {len(matrices)} matrices ({_found(contents)}); say which one"
        )
    return matrices[0]


# ------------------------------------------------------------------------ models
def _labels(contents: Mapping[str, Any], path: Path) -> dict[str, Any]:
    """The optional label fields of a model file, checked and converted."""
    out: dict[str, Any] = {}
    lookup = _casefold_lookup(contents, path)
    for field in ("dof_nodes", "node_ids"):
        key = lookup.get(field.upper())
        if key is None:
            continue
        v = np.asarray(contents[key])
        if v.dtype.kind not in "biuf" or (v.size and not np.all(np.isfinite(v))):
            raise ModelFileError(f"{path}: {key} must be a vector of integers")
        vi = v.ravel().astype(np.int64)
        if not np.array_equal(vi, v.ravel()):
            raise ModelFileError(f"{path}: {key} must be a vector of integers")
        out[field] = vi
    key = lookup.get("DOF_DIRS")
    if key is not None:
        v = contents[key]
        if isinstance(v, str):  # one string: either a single label or a char row
            v = [v]
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
            raise ModelFileError(f"{path}: {key} must be text (a char matrix or a cell of char)")
        out["dof_dirs"] = tuple(s.strip() for s in v)
    key = lookup.get("NODE_COORDS")
    if key is not None:
        v = np.asarray(contents[key])
        if v.dtype.kind not in "biuf" or v.ndim != 2:
            raise ModelFileError(f"{path}: {key} must be a numeric matrix (one row per node)")
        out["node_coords"] = v.astype(float)
    key = lookup.get("NAME")
    if key is not None and isinstance(contents[key], str):
        out["name"] = contents[key]
    return out


def _model_parts(path: Path, contents: Mapping[str, Any]) -> tuple[dict[str, sp.csr_matrix], dict]:
    if contents.get(_FORMAT_KEY) == "rom":
        raise ModelFileError(f"{path}: is a partcb ROM file, not a model (use load_rom)")
    mats = {}
    for role, names in _ROLE_NAMES.items():
        key = _pick(contents, names, path)
        if key is not None:
            mats[role] = _as_matrix(contents[key], path, key)
    return mats, _labels(contents, path)


def _role_matrix(source: Any, role: str, cache: dict) -> tuple[sp.csr_matrix, str]:
    """One matrix given to `load_model` as a file (or directly as a matrix)."""
    if not isinstance(source, str | os.PathLike):
        return _as_matrix(source, Path(f"<{_ROLE_WORDS[role]} matrix>"), role), ""
    key = os.fspath(source)
    if key not in cache:
        cache[key] = _read(source)
    p, contents = cache[key]
    if _extension(p) in _SINGLE_MATRIX:
        name = None
    else:
        # A multi-matrix file names its matrices: look for this role's names first, and
        # fall back to the only matrix in the file.
        name = _pick(contents, _ROLE_NAMES[role], p)
        if name is None and len(_matrix_names(contents)) != 1:
            raise ModelFileError(
                f"{p}: no {_ROLE_WORDS[role]} matrix (looked for "
                f"{', '.join(_ROLE_NAMES[role])}; found: {_found(contents)})"
            )
    k = _matrix_key(p, contents, name)
    return _as_matrix(contents[k], p, k), str(p)


def load_model(
    path: str | os.PathLike | None = None,
    *,
    stiffness: Any = None,
    mass: Any = None,
    damping: Any = None,
    inputs: Any = None,
    sensors: Any = None,
    name: str | None = None,
) -> StructuralModel:
    """Read a structural model (Eq. 1 of the paper) from one model file or a set of matrix files.

    Parameters
    ----------
    path : str or path-like, optional
        A model file: ``.npz`` (partcb's own format), ``.mat`` (MATLAB v4/v5/v7.3 with
        variables ``K``, ``M`` and optional ``C``, ``B0``, ``S1``, ``S2``, ``dof_nodes``,
        ``dof_dirs``, ``node_ids``, ``node_coords``; names case-insensitive, ``KAA/MAA``
        accepted), ``.op4`` (Nastran: ``KAA, MAA`` or ``K, M`` or ``KFF/MFF``,
        ``KGG/MGG``; optional ``BAA`` or ``C``, ``B0``) or ``.full`` (ANSYS MAPDL; the
        constrained DOF are dropped and the DOF map becomes node:direction labels).
    stiffness, mass, damping, inputs, sensors : str, path-like or matrix, optional
        Single-matrix files (``.mtx``, ``.mtx.gz``, ``.npy``) or multi-matrix files (the
        matrix is then looked up by its usual names) for ``K``, ``M``, ``C``, ``B0``
        (N x p) and ``S1`` (q x N, displacement sensors). Given together with ``path``,
        they replace or add to what the model file holds. A matrix object is used as it
        is.
    name : str, optional
        Model name for reports (default: the file's stem, or the name the file stores).

    Returns
    -------
    StructuralModel
        Validated model; labels ``"node:DIR"`` where the file carries them.

    Raises
    ------
    ModelFileError
        A file is missing, unreadable, truncated or lacks K or M.
    ModelError
        The matrices read do not make a valid model (sizes, symmetry, NaN, ...); the
        message starts with the file name(s).
    MissingExtraError
        The format needs an optional package that is not installed.

    Examples
    --------
    >>> model = load_model(stiffness="K.mtx", mass="M.mtx", inputs="B0.mtx")  # doctest: +SKIP
    >>> model = load_model("model.op4")  # doctest: +SKIP
    """
    mats: dict[str, sp.csr_matrix] = {}
    extras: dict[str, Any] = {}
    files: list[str] = []
    cache: dict[str, tuple[Path, dict]] = {}
    if path is not None:
        p, contents = _read(path)
        if _extension(p) in _SINGLE_MATRIX:
            raise ModelFileError(
                f"{p}: a {_extension(p)} file holds a single matrix; pass the files as "
                "load_model(stiffness=..., mass=..., ...)"
            )
        mats, extras = _model_parts(p, contents)
        files.append(str(p))
        extras.setdefault("name", _stem(p))
    given = {"K": stiffness, "M": mass, "C": damping, "B0": inputs, "S1": sensors}
    for role, source in given.items():
        if source is not None:
            mats[role], f = _role_matrix(source, role, cache)
            if f and f not in files:
                files.append(f)
    where = ", ".join(files) or "<matrices>"
    for role in ("K", "M"):
        if role not in mats:
            if path is not None:
                raise ModelFileError(
                    f"{where}: no {_ROLE_WORDS[role]} matrix (looked for "
                    f"{', '.join(_ROLE_NAMES[role])}; found: {_found(contents)})"
                )
            raise ModelFileError(
                f"{where}: no {_ROLE_WORDS[role]} matrix given "
                f"(load_model(stiffness=..., mass=...) needs both)"
            )
    if name is not None:
        extras["name"] = name
    elif "name" not in extras:
        extras["name"] = _stem(Path(files[0])) if files else "model"
    try:
        return StructuralModel(**mats, **extras)
    except ModelError as exc:
        raise ModelError(f"{where}: {exc}") from None


# ------------------------------------------------------------------------ writers
@contextmanager
def _atomic(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it over ``path`` only on success."""
    target = Path(path).expanduser()
    if not target.parent.is_dir():
        raise ModelFileError(f"{target}: cannot write (no such folder {target.parent})")
    tmp = target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")
    try:
        # O_EXCL: never clobber someone else's file; mode 0o666 lets the umask decide.
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        yield tmp
        os.replace(tmp, target)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, PartcbError | KeyboardInterrupt | SystemExit):
            raise
        if isinstance(exc, Exception):
            raise ModelFileError(f"{target}: cannot write ({_why(exc)})") from exc
        raise


def _csr_arrays(name: str, A: sp.spmatrix) -> dict[str, np.ndarray]:
    A = sp.csr_matrix(A)
    A.sort_indices()
    return {
        f"{name}.data": A.data,
        f"{name}.indices": A.indices,
        f"{name}.indptr": A.indptr,
        f"{name}.shape": np.asarray(A.shape, dtype=np.int64),
    }


def _model_variables(model: StructuralModel) -> dict[str, Any]:
    """Matrices and labels of a model, by their partcb names (None entries dropped)."""
    out: dict[str, Any] = {}
    for key in ("K", "M", "C", "B0", "S1", "S2"):
        A = getattr(model, key)
        if A is not None:
            out[key] = A
    if model.dof_nodes is not None:
        out["dof_nodes"] = np.asarray(model.dof_nodes, dtype=np.int64)
    if model.dof_dirs is not None:
        out["dof_dirs"] = list(model.dof_dirs)
    if model.node_coords is not None:
        out["node_ids"] = np.asarray(model.node_ids, dtype=np.int64)
        out["node_coords"] = np.asarray(model.node_coords, dtype=float)
    out["name"] = model.name
    return out


def _write_npz(tmp: Path, variables: Mapping[str, Any], kind: str) -> None:
    arrays: dict[str, np.ndarray] = {_FORMAT_KEY: np.asarray(kind), "partcb_version": _version()}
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


def _version() -> np.ndarray:
    from . import __version__

    return np.asarray(__version__)


def _mat_value(v: Any) -> Any:
    if isinstance(v, list | tuple):
        return np.asarray([str(s) for s in v], dtype=str) if len(v) else np.zeros((0, 0))
    if isinstance(v, np.ndarray) and v.ndim == 1:
        return v[:, None]  # MATLAB vectors are columns
    return v


def _write_mat5(tmp: Path, variables: Mapping[str, Any]) -> None:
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


def _write_mat73(tmp: Path, variables: Mapping[str, Any]) -> None:
    h5py = _import("h5py")
    with h5py.File(tmp, "w", userblock_size=512) as f:
        for key, v in variables.items():
            _h5_write(f, key, v)
    # MATLAB recognises a v7.3 file by this 128-byte text header in the user block.
    head = _MAT73_HEADER.ljust(116).encode("ascii") + b"\x00" * 8 + b"\x00\x02IM"
    with open(tmp, "r+b") as f:
        f.write(head)


def _write_op4(tmp: Path, named: Mapping[str, Any], binary: bool) -> None:
    _import("pyyeti")
    from pyyeti.nastran import op4

    mats = {}
    for key, A in named.items():
        if len(key) > 8:
            raise ValueError(f"OP4 matrix names have at most 8 characters, got {key!r}")
        mats[key] = sp.coo_matrix(A) if sp.issparse(A) else np.asarray(A, dtype=float)
    op4.write(str(tmp), mats, binary=binary, digits=16)


_OP4_NAMES = {"K": "KAA", "M": "MAA", "C": "BAA", "B0": "B0", "S1": "S1", "S2": "S2"}


def _format(path: Path, fmt: str | None, allowed: Sequence[str]) -> str:
    if fmt is None:
        fmt = _extension(path).lstrip(".")
    if fmt not in allowed:
        raise ModelFileError(
            f"{path}: cannot write format {fmt or '(no extension)'!r}; "
            f"expected one of {', '.join(allowed)}"
        )
    return fmt


def save_model(
    model: StructuralModel, path: str | os.PathLike, *, format: str | None = None
) -> Path:
    """Write a model so that `load_model` reads it back unchanged.

    Parameters
    ----------
    model : StructuralModel
    path : str or path-like
        Output file; the format follows from the extension unless ``format`` is given.
    format : {"npz", "mat", "mat73", "op4", "op4-ascii"}, optional
        ``"npz"``: partcb's own format (matrices, labels, node coordinates, name; no
        pickles). ``"mat"``: MATLAB v5 (scipy). ``"mat73"``: MATLAB v7.3 (HDF5, needs
        h5py), for variables over 2 GB. ``"op4"``/``"op4-ascii"``: Nastran OP4 binary or
        ASCII as ``KAA, MAA, BAA, B0, S1, S2`` (no labels: OP4 carries none).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ModelFileError
        Unknown format or the write failed (then no output file is left behind).
    """
    target = Path(path).expanduser()
    fmt = _format(target, format, ("npz", "mat", "mat73", "op4", "op4-ascii"))
    variables = _model_variables(model)
    with _atomic(target) as tmp:
        if fmt == "npz":
            _write_npz(tmp, variables, "model")
        elif fmt == "mat":
            _write_mat5(tmp, variables)
        elif fmt == "mat73":
            _write_mat73(tmp, variables)
        else:
            named = {_OP4_NAMES[k]: v for k, v in variables.items() if k in _OP4_NAMES}
            _write_op4(tmp, named, binary=fmt == "op4")
    return target


def save_matrix(
    A: Any, path: str | os.PathLike, name: str | None = None, *, format: str | None = None
) -> Path:
    """Write one matrix so that `read_matrix` reads it back unchanged.

    Parameters
    ----------
    A : sparse matrix or array
    path : str or path-like
        Output file; the format follows from the extension unless ``format`` is given.
    name : str, optional
        Variable name in ``.op4`` (at most 8 characters), ``.mat`` and ``.npz`` files
        (default: the file's stem, upper case for OP4).
    format : {"mtx", "mtx.gz", "op4", "op4-ascii", "mat", "npz"}, optional
        Matrix Market (symmetry detected, full double precision, gzip for ``mtx.gz``),
        Nastran OP4 binary or ASCII (16 digits), MATLAB v5, or partcb's ``.npz``.

    Returns
    -------
    Path
        The file written.
    """
    import scipy.io as sio

    target = Path(path).expanduser()
    fmt = _format(target, format, ("mtx", "mtx.gz", "op4", "op4-ascii", "mat", "npz"))
    A = sp.csr_matrix(A, dtype=float) if sp.issparse(A) else np.asarray(A, dtype=float)
    var = name or _stem(target)
    with _atomic(target) as tmp:
        if fmt in ("mtx", "mtx.gz"):
            opener = gzip.open if fmt == "mtx.gz" else open
            with opener(tmp, "wb") as f:
                # precision=None writes the shortest text that round-trips every double.
                sio.mmwrite(f, A)
        elif fmt in ("op4", "op4-ascii"):
            _write_op4(tmp, {(name or _stem(target).upper())[:8]: A}, binary=fmt == "op4")
        elif fmt == "mat":
            _write_mat5(tmp, {var: A})
        else:
            _write_npz(tmp, {var: sp.csr_matrix(A) if sp.issparse(A) else A}, "matrix")
    return target


# ------------------------------------------------------------------------ ROM files
@dataclass(frozen=True, eq=False)
class RomFile:
    """A reduced model read back from a file written by `save_rom`.

    Attributes
    ----------
    K_red, M_red : ndarray, shape (N_r, N_r)
        ``T'KT`` and ``T'MT`` (Eq. 14).
    B_red : ndarray, shape (N_r, p) or None
        ``T'B0``.
    C_red : ndarray or None
        ``T'CT`` where the model had a C.
    S1_red, S2_red : ndarray, shape (q, N_r) or None
        ``S1 T``, ``S2 T``.
    Phi : ndarray, shape (N_r, N_r)
        Reduced eigenvectors (Eq. 15).
    T : ndarray, shape (N, N_r) or None
        The basis, when it was saved.
    eigenvalues : ndarray, shape (N_r,)
        Reduced ``omega*^2``, ascending.
    A, B, C, D : ndarray
        The modal state-space of Eq. (18), with damping ``xi``.
    retained : ndarray of int
        Retained physical DOF of the full model.
    retained_labels : tuple of str
        Their labels (``"node:DIR"`` or the index).
    xi : float or ndarray
        Modal damping ratio(s) used in ``A``.
    method : str
        Reduction method.
    n_full : int
        DOF of the full model.
    settings : dict
        Settings recorded by the writer (from JSON).
    """

    K_red: np.ndarray
    M_red: np.ndarray
    B_red: np.ndarray | None
    C_red: np.ndarray | None
    S1_red: np.ndarray | None
    S2_red: np.ndarray | None
    Phi: np.ndarray | None
    T: np.ndarray | None
    eigenvalues: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    retained: np.ndarray
    retained_labels: tuple[str, ...]
    xi: float | np.ndarray
    method: str
    n_full: int
    settings: dict

    @property
    def n_r(self) -> int:
        """Reduced dimension N_r."""
        return self.eigenvalues.size

    @property
    def freq_hz(self) -> np.ndarray:
        """Natural frequencies [Hz] of the reduced model (round-off negatives give 0)."""
        return np.sqrt(np.clip(self.eigenvalues, 0, None)) / (2 * np.pi)

    def to_control(self):
        """The modal state-space ``(A, B, C, D)`` of Eq. (18) as a python-control ``StateSpace``."""
        control = _import("control")
        return control.ss(self.A, self.B, self.C, self.D)


# Fields of a ROM file: name -> kind ("matrix", "vector", "ivector", "labels", "str", "opt").
_ROM_MATRICES = ("K_red", "M_red", "A", "B", "C", "D")
_ROM_OPTIONAL = ("B_red", "C_red", "S1_red", "S2_red", "Phi", "T")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, set | frozenset):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def save_rom(
    rom,
    path: str | os.PathLike,
    *,
    xi: float | np.ndarray = 0.0,
    include_T: bool = False,
    settings: dict | None = None,
) -> Path:
    """Write a reduced model, with its modal state-space (Eq. 18), to ``.npz`` or ``.mat``.

    Parameters
    ----------
    rom : ReducedModel
        Result of `partcb.reduction.reduce`.
    path : str or path-like
        ``.npz`` (no pickles; read back with `load_rom`) or ``.mat`` (MATLAB v5).
    xi : float or ndarray, shape (N_r,)
        Modal damping ratio(s) of the state-space ``A`` matrix.
    include_T : bool
        Also store the basis T (N x N_r, dense: it can be big).
    settings : dict, optional
        Settings to record (stored as a JSON string).

    Returns
    -------
    Path
        The file written.

    Notes
    -----
    Stored: ``K_red, M_red`` (Eq. 14), ``B_red = T'B0``, ``C_red``, ``S1_red``, ``S2_red``
    (where the model has them), ``Phi`` and ``eigenvalues`` (Eq. 15, ascending), the
    modal state-space ``A, B, C, D`` of Eq. (18) (``B`` has no columns without B0, ``C``
    no rows without S1/S2), ``retained``, ``retained_labels``, ``xi``, ``method``,
    ``n_full``, ``settings`` and, if asked, ``T``.
    """
    import dataclasses

    target = Path(path).expanduser()
    fmt = _format(target, None, ("npz", "mat"))
    if include_T and rom.T is None:
        raise ModelError("include_T: this reduced model was built without keeping T (keep_T)")
    try:
        text = json.dumps(settings or {}, sort_keys=True, default=_jsonable)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"settings cannot be stored as JSON: {exc}") from None
    n = rom.n_r
    # A model without B0 or sensors still has a state-space, with no inputs or outputs.
    full_io = rom
    if rom.B_red is None:
        full_io = dataclasses.replace(full_io, B_red=np.zeros((n, 0)))
    if rom.S1_red is None:
        full_io = dataclasses.replace(full_io, S1_red=np.zeros((0, n)), S2_red=np.zeros((0, n)))
    A, B, C, D = full_io.state_space(xi)
    xi_arr = np.asarray(xi, dtype=float)
    variables: dict[str, Any] = {
        "K_red": rom.K_red,
        "M_red": rom.M_red,
        "eigenvalues": rom.omega2,
        "A": A,
        "B": B,
        "C": C,
        "D": D,
        "retained": np.asarray(rom.retained, dtype=np.int64),
        "retained_labels": list(rom.labels),
        "xi": xi_arr,
        "method": str(rom.method),
        "n_full": np.asarray(rom.n_full, dtype=np.int64),
        "settings": text,
    }
    for key in _ROM_OPTIONAL:
        v = getattr(rom, key)
        if v is not None and (key != "T" or include_T):
            variables[key] = np.asarray(v)
    with _atomic(target) as tmp:
        if fmt == "npz":
            _write_npz(tmp, variables, "rom")
        else:
            variables["partcb_format"] = "rom"
            _write_mat5(tmp, variables)
    return target


def load_rom(path: str | os.PathLike) -> RomFile:
    """Read a reduced model written by `save_rom`.

    Parameters
    ----------
    path : str or path-like
        A ``.npz`` or ``.mat`` ROM file.

    Returns
    -------
    RomFile

    Raises
    ------
    ModelFileError
        Missing, corrupt, not a ROM file, or inconsistent array shapes.
    """
    p = Path(path).expanduser()
    ext = _extension(p)
    if ext not in (".npz", ".mat"):
        raise ModelFileError(f"{p}: a ROM file is .npz or .mat, not {ext or '(no extension)'!r}")
    p, contents = _read(p)
    kind = contents.get(_FORMAT_KEY)
    if kind != "rom":
        what = "a partcb model file" if kind == "model" else "not a partcb ROM file"
        raise ModelFileError(f"{p}: is {what} (no ROM marker); use load_model for models")
    required = (*_ROM_MATRICES, "eigenvalues", "retained", "n_full")
    missing = [k for k in required if k not in contents]
    if missing:
        raise ModelFileError(f"{p}: ROM file lacks {', '.join(missing)}")

    def mat(key: str) -> np.ndarray:
        v = contents[key]
        a = v.toarray() if sp.issparse(v) else np.asarray(v)
        if a.dtype.kind not in "biuf" or a.ndim != 2:
            raise ModelFileError(f"{p}: {key} must be a real matrix, got shape {a.shape}")
        return a.astype(float)

    def vec(key: str, dtype) -> np.ndarray:
        a = np.asarray(contents[key])
        if a.dtype.kind not in "biuf":
            raise ModelFileError(f"{p}: {key} must be numeric")
        return a.ravel().astype(dtype)

    fields = {k: mat(k) for k in _ROM_MATRICES}
    for k in _ROM_OPTIONAL:
        fields[k] = mat(k) if k in contents else None
    eig = vec("eigenvalues", float)
    n = eig.size
    A, B, C, D = (fields[k] for k in ("A", "B", "C", "D"))
    ok = (
        A.shape == (2 * n, 2 * n)
        and B.shape[0] == 2 * n
        and C.shape[1] == 2 * n
        and D.shape == (C.shape[0], B.shape[1])
        and fields["K_red"].shape == (n, n)
        and fields["M_red"].shape == (n, n)
    )
    if not ok:
        raise ModelFileError(
            f"{p}: inconsistent ROM shapes (A {A.shape}, B {B.shape}, C {C.shape}, "
            f"D {D.shape}, {n} eigenvalues)"
        )
    xi = np.asarray(contents.get("xi", 0.0), dtype=float)
    xi_val: float | np.ndarray = float(xi.ravel()[0]) if xi.size == 1 else xi.ravel()
    labels = contents.get("retained_labels", [])
    labels = [labels] if isinstance(labels, str) else list(labels)
    retained = vec("retained", np.int64)
    if len(labels) != retained.size:
        labels = [str(i) for i in retained]
    settings_text = contents.get("settings", "{}")
    try:
        settings = json.loads(settings_text) if isinstance(settings_text, str) else {}
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{p}: settings are not valid JSON ({exc})") from None
    return RomFile(
        **fields,
        eigenvalues=eig,
        retained=retained,
        retained_labels=tuple(labels),
        xi=xi_val,
        method=str(contents.get("method", "")),
        n_full=int(vec("n_full", np.int64)[0]),
        settings=settings if isinstance(settings, dict) else {},
    )
