"""ANSYS MAPDL ``.full`` files (ansys-mapdl-reader): K, M and the DOF map."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import ModelFileError, require
from .common import reading

__all__ = ["read_full"]


# ANSYS DOF reference numbers (fdfull.inc) -> partcb direction names (rotations as RX..RZ,
# the names `partcb.model.DIRECTIONS` uses); other physics keep ANSYS's names.
_ANSYS_DOF = {1: "UX", 2: "UY", 3: "UZ", 4: "RX", 5: "RY", 6: "RZ", 7: "AX", 8: "AY", 9: "AZ"}
_ANSYS_DOF.update({10: "VX", 11: "VY", 12: "VZ", 16: "WARP", 19: "PRES", 20: "TEMP"})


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


def read_full(path: Path) -> dict[str, Any]:
    """Read K, M and the DOF map of an ANSYS ``.full`` file (constrained DOF dropped)."""
    reader = require("ansys.mapdl.reader", "ansys", "ANSYS .full files")
    from ansys.mapdl.reader.common import read_table

    with reading(path, "ANSYS file"):
        full = reader.read_binary(str(path))
    if type(full).__name__ != "FullFile":
        raise ModelFileError(f"{path}: is an ANSYS {type(full).__name__}, not a .full file")
    with reading(path, "ANSYS .full file"):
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
