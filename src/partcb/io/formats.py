"""The one registry of file formats: what reads and writes each, by extension or name."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ModelFileError
from .ansys import read_full
from .common import existing, extension
from .mat import read_mat, write_mat5, write_mat73
from .mtx import read_mtx, write_mtx
from .npz import read_npy, read_npz, write_npz
from .op4 import read_op4, write_matrix_op4, write_model_op4

__all__ = [
    "Format",
    "FORMATS",
    "MODEL_EXTENSIONS",
    "SINGLE_MATRIX",
    "read_file",
    "writer",
]


@dataclass(frozen=True)
class Format:
    """One file format.

    Attributes
    ----------
    name : str
        The name ``save_model(format=)`` / ``save_matrix(format=)`` take.
    extensions : tuple of str
        Extensions it is read from (and written to by default); empty for a write
        variant of another format (``mat73``, ``op4-ascii``).
    read : callable or None
        ``read(path) -> {variable name: value}``.
    write_model : callable or None
        ``write_model(tmp, variables)`` with the model's variables by partcb name.
    write_matrix : callable or None
        ``write_matrix(tmp, A, name, stem)``: one matrix, named ``name`` (or after the
        file's ``stem``).
    single_matrix : bool
        The format holds exactly one matrix (a model is then several files).
    """

    name: str
    extensions: tuple[str, ...]
    read: Callable[[Path], dict[str, Any]] | None = None
    write_model: Callable[[Path, Any], None] | None = None
    write_matrix: Callable[[Path, Any, str | None, str], None] | None = None
    single_matrix: bool = False


def _mtx_matrix(tmp: Path, A: Any, name: str | None, stem: str, gz: bool = False) -> None:
    write_mtx(tmp, A, gz=gz)


def _npz_model(tmp: Path, variables: Any) -> None:
    write_npz(tmp, variables, "model")


def _npz_matrix(tmp: Path, A: Any, name: str | None, stem: str) -> None:
    write_npz(tmp, {name or stem: A}, "matrix")


def _mat_matrix(tmp: Path, A: Any, name: str | None, stem: str) -> None:
    write_mat5(tmp, {name or stem: A})


#: Every format partcb reads or writes, in the order messages list them.
FORMATS: tuple[Format, ...] = (
    Format("mtx", (".mtx",), read_mtx, write_matrix=_mtx_matrix, single_matrix=True),
    Format(
        "mtx.gz",
        (".mtx.gz",),
        read_mtx,
        write_matrix=functools.partial(_mtx_matrix, gz=True),
        single_matrix=True,
    ),
    Format("npy", (".npy",), read_npy, single_matrix=True),
    Format("npz", (".npz",), read_npz, _npz_model, _npz_matrix),
    Format("mat", (".mat",), read_mat, write_mat5, _mat_matrix),
    Format("mat73", (), write_model=write_mat73),
    Format("op4", (".op4",), read_op4, write_model_op4, write_matrix_op4),
    Format(
        "op4-ascii",
        (),
        write_model=functools.partial(write_model_op4, binary=False),
        write_matrix=functools.partial(write_matrix_op4, binary=False),
    ),
    Format("full", (".full",), read_full),
)

_BY_EXTENSION = {ext: f for f in FORMATS for ext in f.extensions}

#: File extensions `partcb.io.load_model` understands.
MODEL_EXTENSIONS: tuple[str, ...] = tuple(_BY_EXTENSION)

#: Extensions of the formats that hold exactly one matrix.
SINGLE_MATRIX: tuple[str, ...] = tuple(e for e, f in _BY_EXTENSION.items() if f.single_matrix)


def read_file(path: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """Read any supported file into ``{variable name: value}``, dispatching on the extension."""
    p = Path(path).expanduser()
    ext = extension(p)
    if ext not in _BY_EXTENSION:
        raise ModelFileError(
            f"{p}: unknown file type {ext or '(no extension)'!r}; "
            f"expected one of {', '.join(MODEL_EXTENSIONS)}"
        )
    p = existing(p)
    return p, _BY_EXTENSION[ext].read(p)


def writer(
    path: Path, fmt: str | None, kind: str, allowed: tuple[str, ...] | None = None
) -> Callable:
    """The ``write_model`` or ``write_matrix`` (``kind``) of ``fmt`` (default: by extension).

    ``allowed`` narrows the formats further (ROM files: npz and mat only).
    """
    names = [f.name for f in FORMATS if getattr(f, kind) is not None]
    if allowed is not None:
        names = [n for n in names if n in allowed]
    if fmt is None:
        fmt = extension(path).lstrip(".")
    if fmt not in names:
        raise ModelFileError(
            f"{path}: cannot write format {fmt or '(no extension)'!r}; "
            f"expected one of {', '.join(names)}"
        )
    return getattr(next(f for f in FORMATS if f.name == fmt), kind)
