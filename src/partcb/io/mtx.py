"""Matrix Market files (``.mtx``, ``.mtx.gz``): one matrix per file (scipy)."""

from __future__ import annotations

import gzip
from pathlib import Path
from typing import Any

from .common import extension, reading, stem

__all__ = ["read_mtx", "write_mtx"]


# ------------------------------------------------------------------------ readers
# Every reader has the same signature, reader(path) -> {variable name: value}, with values
# numpy arrays, scipy sparse matrices, str or lists of str. Single-matrix formats use the
# file's stem as the only name.
def read_mtx(path: Path) -> dict[str, Any]:
    """Read one Matrix Market matrix, named after the file's stem."""
    import scipy.io as sio

    with reading(path, "Matrix Market file"):
        if extension(path) == ".mtx.gz":
            with gzip.open(path, "rb") as f:
                A = sio.mmread(f)
        else:
            A = sio.mmread(str(path))
    return {stem(path): A}


def write_mtx(tmp: Path, A: Any, gz: bool = False) -> None:
    """Write one matrix in Matrix Market format (symmetry detected, full precision)."""
    import scipy.io as sio

    opener = gzip.open if gz else open
    with opener(tmp, "wb") as f:
        # precision=None writes the shortest text that round-trips every double.
        sio.mmwrite(f, A)
