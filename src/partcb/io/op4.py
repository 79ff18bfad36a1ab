"""Nastran OP4 files, ASCII or binary (pyyeti)."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import ModelFileError, require
from .common import reading

__all__ = ["OP4_NAMES", "read_op4", "write_op4", "write_model_op4", "write_matrix_op4"]


def read_op4(path: Path) -> dict[str, Any]:
    """Read every matrix of a Nastran OP4 file (names upper case)."""
    require("pyyeti", "nastran", "Nastran OP4 files")
    from pyyeti.nastran import op4

    with reading(path, "Nastran OP4 file"), warnings.catch_warnings():
        # pyyeti only warns on a file cut short after a complete matrix: that is an error here.
        warnings.filterwarnings("error", message="Premature end-of-file")
        # sparse=None keeps each matrix as it was written (dense or sparse), so a large
        # sparse KAA never becomes dense here.
        raw = op4.read(str(path), sparse=None)
    if not raw:
        raise ModelFileError(f"{path}: the OP4 file holds no matrices")
    return {k.upper(): v for k, v in raw.items()}


def write_op4(tmp: Path, named: Mapping[str, Any], binary: bool) -> None:
    """Write named matrices as a Nastran OP4 file (binary or ASCII, 16 digits)."""
    require("pyyeti", "nastran", "Nastran OP4 files")
    from pyyeti.nastran import op4

    mats = {}
    for key, A in named.items():
        if len(key) > 8:
            raise ValueError(f"OP4 matrix names have at most 8 characters, got {key!r}")
        mats[key] = sp.coo_matrix(A) if sp.issparse(A) else np.asarray(A, dtype=float)
    op4.write(str(tmp), mats, binary=binary, digits=16)


OP4_NAMES = {"K": "KAA", "M": "MAA", "C": "BAA", "B0": "B0", "S1": "S1", "S2": "S2"}


def write_model_op4(tmp: Path, variables: Mapping[str, Any], binary: bool = True) -> None:
    """A model as ``KAA, MAA, BAA, B0, S1, S2`` (OP4 carries no labels)."""
    write_op4(tmp, {OP4_NAMES[k]: v for k, v in variables.items() if k in OP4_NAMES}, binary)


def write_matrix_op4(tmp: Path, A: Any, name: str | None, stem: str, binary: bool = True) -> None:
    """One matrix, named ``name`` or the file's stem in upper case (8 characters at most)."""
    write_op4(tmp, {(name or stem.upper())[:8]: A}, binary=binary)
