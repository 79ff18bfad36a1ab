"""Helpers every file format shares: extensions, one-line read errors, atomic writes."""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import ModelFileError, PartcbError

__all__ = [
    "FORMAT_KEY",
    "CSR_PARTS",
    "extension",
    "stem",
    "why",
    "reading",
    "existing",
    "as_matrix",
    "casefold_lookup",
    "matrix_names",
    "pick",
    "found",
    "atomic",
    "version_array",
    "jsonable",
]


# partcb's own .npz layout: a marker, and "NAME.data/.indices/.indptr/.shape" per sparse matrix.
FORMAT_KEY = "partcb_format"


CSR_PARTS = ("data", "indices", "indptr", "shape")


# ------------------------------------------------------------------------ helpers
def extension(path: Path) -> str:
    """The lower-case extension, ``.mtx.gz`` counted as one."""
    name = path.name.lower()
    return ".mtx.gz" if name.endswith(".mtx.gz") else path.suffix.lower()


def stem(path: Path) -> str:
    """The file name without its extension (``.mtx.gz`` as one)."""
    name = path.name
    return name[: -len(".mtx.gz")] if name.lower().endswith(".mtx.gz") else path.stem


def why(exc: BaseException) -> str:
    """One short line describing a library exception, for error messages."""
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    msg = msg if len(msg) <= 160 else msg[:157] + "..."
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


@contextmanager
def reading(path: Path, what: str) -> Iterator[None]:
    """Turn any library failure while reading ``path`` into one `ModelFileError` line."""
    try:
        yield
    except PartcbError:
        raise
    except Exception as exc:  # noqa: BLE001 - a corrupt file can make a library raise anything
        raise ModelFileError(f"{path}: cannot read {what} ({why(exc)})") from exc


def existing(path: str | os.PathLike) -> Path:
    """``path`` as a `Path` if it is an existing file, else a `ModelFileError`."""
    p = Path(path).expanduser()
    if p.is_dir():
        raise ModelFileError(f"{p}: is a folder, not a file")
    if not p.is_file():
        raise ModelFileError(f"{p}: no such file")
    return p


def as_matrix(value: Any, path: Path, var: str) -> sp.csr_matrix:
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


def casefold_lookup(contents: Mapping[str, Any], path: Path) -> dict[str, str]:
    """Upper-case name -> stored name; a `ModelFileError` if two differ only in case."""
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


def matrix_names(contents: Mapping[str, Any]) -> list[str]:
    """Names of the variables that can be matrices (labels and text left out), sorted."""
    return sorted(
        k
        for k, v in contents.items()
        if k.upper() not in _LABEL_NAMES
        and (sp.issparse(v) or (isinstance(v, np.ndarray) and v.dtype.kind in "biufc"))
    )


def pick(contents: Mapping[str, Any], names: Sequence[str], path: Path) -> str | None:
    """The stored name of the first of ``names`` present (case-insensitive), or None."""
    lookup = casefold_lookup(contents, path)
    for n in names:
        if n.upper() in lookup:
            return lookup[n.upper()]
    return None


def found(contents: Mapping[str, Any]) -> str:
    """The matrix names in ``contents``, for error messages."""
    return ", ".join(matrix_names(contents)) or "no matrices"


# ------------------------------------------------------------------------ writers
@contextmanager
def atomic(path: str | os.PathLike) -> Iterator[Path]:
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
            raise ModelFileError(f"{target}: cannot write ({why(exc)})") from exc
        raise


def version_array() -> np.ndarray:
    """The partcb version as a 0-d string array (stored in every file written)."""
    from ..version import __version__

    return np.asarray(__version__)


def jsonable(x: Any) -> Any:
    """``x`` with numpy values, paths and sets made plain JSON (non-finite floats: None)."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, set | frozenset):
        return sorted(jsonable(v) for v in x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x
