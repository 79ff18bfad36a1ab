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

One module per format (`partcb.io.mtx`, `.npz`, `.mat`, `.op4`, `.ansys`), one registry
of them (`partcb.io.formats.FORMATS`), ROM files in `partcb.io.rom`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import MissingExtraError, ModelError, ModelFileError, option
from ..model import StructuralModel, collocated_outputs
from .common import (
    FORMAT_KEY,
    as_matrix,
    atomic,
    casefold_lookup,
    extension,
    found,
    matrix_names,
    pick,
    stem,
)
from .formats import FORMATS, MODEL_EXTENSIONS, SINGLE_MATRIX, Format, read_file, writer
from .rom import load_rom, save_rom

__all__ = [
    "ModelFileError",
    "MissingExtraError",
    "Format",
    "FORMATS",
    "load_model",
    "read_matrix",
    "save_model",
    "save_matrix",
    "save_rom",
    "load_rom",
    "MODEL_EXTENSIONS",
]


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
    p, contents = read_file(path)
    key = _matrix_key(p, contents, name)
    return as_matrix(contents[key], p, key)


def _matrix_key(path: Path, contents: Mapping[str, Any], name: str | Sequence[str] | None) -> str:
    if extension(path) in SINGLE_MATRIX:
        return next(iter(contents))
    if name is not None:
        names = [name] if isinstance(name, str) else list(name)
        key = pick(contents, names, path)
        if key is None:
            raise ModelFileError(
                f"{path}: no matrix named {' or '.join(names)} (found: {found(contents)})"
            )
        return key
    matrices = matrix_names(contents)
    if len(matrices) != 1:
        raise ModelFileError(
            f"{path}: holds {len(matrices)} matrices ({found(contents)}); say which one"
        )
    return matrices[0]


# ------------------------------------------------------------------------ models
def _labels(contents: Mapping[str, Any], path: Path) -> dict[str, Any]:
    """The optional label fields of a model file, checked and converted."""
    out: dict[str, Any] = {}
    lookup = casefold_lookup(contents, path)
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
    if contents.get(FORMAT_KEY) == "rom":
        raise ModelFileError(f"{path}: is a partcb ROM file, not a model (use load_rom)")
    mats = {}
    for role, names in _ROLE_NAMES.items():
        key = pick(contents, names, path)
        if key is not None:
            mats[role] = as_matrix(contents[key], path, key)
    return mats, _labels(contents, path)


def _role_matrix(source: Any, role: str, cache: dict) -> tuple[sp.csr_matrix, str]:
    """One matrix given to `load_model` as a file (or directly as a matrix)."""
    if not isinstance(source, str | os.PathLike):
        return as_matrix(source, Path(f"<{_ROLE_WORDS[role]} matrix>"), role), ""
    key = os.fspath(source)
    if key not in cache:
        cache[key] = read_file(source)
    p, contents = cache[key]
    if extension(p) in SINGLE_MATRIX:
        name = None
    else:
        # A multi-matrix file names its matrices: look for this role's names first, and
        # fall back to the only matrix in the file.
        name = pick(contents, _ROLE_NAMES[role], p)
        if name is None and len(matrix_names(contents)) != 1:
            raise ModelFileError(
                f"{p}: no {_ROLE_WORDS[role]} matrix (looked for "
                f"{', '.join(_ROLE_NAMES[role])}; found: {found(contents)})"
            )
    k = _matrix_key(p, contents, name)
    return as_matrix(contents[k], p, k), str(p)


def load_model(
    path: str | os.PathLike | None = None,
    *,
    stiffness: Any = None,
    mass: Any = None,
    damping: Any = None,
    inputs: Any = None,
    sensors: Any = None,
    name: str | None = None,
    symmetry_rtol: float | None = None,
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
        Model name for reports (default: the name the model file stores or its stem;
        for single-matrix files their names, ``"K.mtx + M.mtx"``).
    symmetry_rtol : float, optional
        Relative tolerance of the symmetry check of K, M and C (default: that of
        `StructuralModel`, 1e-10); exporters that write both triangles in single
        precision need about 1e-6.

    Returns
    -------
    StructuralModel
        Validated model; labels ``"node:DIR"`` where the file carries them. A model with
        inputs and no sensors gets the collocated outputs ``S1 = B0'``
        (`partcb.model.collocated_outputs`, as the CLI).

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
        p, contents = read_file(path)
        if extension(p) in SINGLE_MATRIX:
            raise ModelFileError(
                f"{p}: a {extension(p)} file holds a single matrix; give the files one by "
                f"one: {option('stiffness', metavar='FILE')}, {option('mass', metavar='FILE')}"
                ", ..."
            )
        mats, extras = _model_parts(p, contents)
        files.append(str(p))
        extras.setdefault("name", stem(p))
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
                    f"{', '.join(_ROLE_NAMES[role])}; found: {found(contents)})"
                )
            raise ModelFileError(
                f"{where}: no {_ROLE_WORDS[role]} matrix given "
                f"(load_model(stiffness=..., mass=...) needs both)"
            )
    if name is not None:
        extras["name"] = name
    elif "name" not in extras:
        # "K" (the stem of K.mtx) is no name for a model: the files' names say more
        extras["name"] = " + ".join(Path(f).name for f in files) if files else "model"
    if symmetry_rtol is not None:
        extras["symmetry_rtol"] = symmetry_rtol
    try:
        model = StructuralModel(**mats, **extras)
    except ModelError as exc:
        raise exc.within(where) from None
    return collocated_outputs(model)


# ------------------------------------------------------------------------ writers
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
    write = writer(target, format, "write_model")
    variables = _model_variables(model)
    with atomic(target) as tmp:
        write(tmp, variables)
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
    target = Path(path).expanduser()
    write = writer(target, format, "write_matrix")
    A = sp.csr_matrix(A, dtype=float) if sp.issparse(A) else np.asarray(A, dtype=float)
    with atomic(target) as tmp:
        write(tmp, A, name, stem(target))
    return target
