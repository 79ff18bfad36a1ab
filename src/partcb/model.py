"""The structural control model of Eq. (1): ``M D'' + C D' + K D = B0 u``, ``Y = S1 D + S2 D'``.

A `StructuralModel` is an immutable, validated container of sparse matrices plus the
DOF labels (node id and direction) that let users name DOF as ``"1203:UY"``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import ModelError, PartcbError, option
from .validate import refuse

__all__ = [
    "PartcbError",
    "ModelError",
    "StructuralModel",
    "collocated_outputs",
    "parse_dofs",
    "retained_dofs",
]

#: Directions of the usual six nodal DOF, in their conventional order.
DIRECTIONS = ("UX", "UY", "UZ", "RX", "RY", "RZ")


def _real_dtype(dtype: np.dtype, name: str) -> None:
    """Refuse what a float conversion would silently change: complex, bool, text."""
    if dtype.kind == "c":
        raise ModelError(
            f"{name} is complex; partcb models are real (give the real part explicitly "
            "if the imaginary part is structural damping you mean to drop)"
        )
    if dtype.kind not in "iuf":
        raise ModelError(f"{name} must hold real numbers, got an array of dtype {dtype}")


def _as_csr(A, name: str) -> sp.csr_matrix:
    if sp.issparse(A):
        _real_dtype(A.dtype, name)
        A = sp.csr_matrix(A, dtype=float)
    else:
        try:
            arr = np.asarray(A)
        except (ValueError, TypeError) as exc:  # ragged nested lists
            raise ModelError(f"{name} is not a matrix of numbers: {exc}") from None
        _real_dtype(arr.dtype, name)
        A = arr.astype(float)
        if A.ndim == 1:
            A = A[:, None]
        if A.ndim != 2:
            raise ModelError(f"{name} must be a 2-D matrix, got an array of shape {A.shape}")
        A = sp.csr_matrix(A)
    A.sum_duplicates()
    A.eliminate_zeros()
    if A.nnz and not np.all(np.isfinite(A.data)):
        bad = np.flatnonzero(~np.isfinite(A.data))[0]
        row = np.searchsorted(A.indptr, bad, side="right") - 1
        raise ModelError(
            f"{name} has a non-finite entry ({A.data[bad]}) at ({row}, {A.indices[bad]})"
        )
    return A


#: A tolerated asymmetry above this (relative to max |A|) is more than the round-off of
#: an assembly in double precision: the symmetrisation is announced by a warning.
SYMMETRY_QUIET_RTOL = 1e-12


def _symmetric(A: sp.csr_matrix, name: str, rtol: float) -> sp.csr_matrix:
    """``A`` if symmetric; ``(A + A')/2`` if its asymmetry is within ``rtol``; else refused.

    Every solver and eigen-solver of partcb assumes a symmetric matrix (and reads one
    triangle, or both), so a tolerated asymmetric matrix is replaced by its symmetric
    part, with a warning that gives the measured asymmetry where it exceeds round-off.
    """
    if A.nnz == 0:
        return A
    D = (A - A.T).tocoo()
    D.eliminate_zeros()
    if D.nnz == 0:
        return A
    k = int(np.argmax(np.abs(D.data)))
    scale = float(np.abs(A.data).max())
    rel = abs(D.data[k]) / scale
    where = (
        f"max |{name} - {name}'| = {abs(D.data[k]):.3g} at ({D.row[k]}, {D.col[k]}) is "
        f"{rel:.2g} of max |{name}| = {scale:.3g}"
    )
    if rel > rtol:
        raise ModelError(
            f"{name} is not symmetric: {where}, above the symmetry tolerance {rtol:.2g} "
            f"(raise {option('symmetry_rtol')} if that asymmetry is round-off of the exporter)",
            param="symmetry_rtol",
        )
    if rel > SYMMETRY_QUIET_RTOL:
        warnings.warn(
            f"{name} is not symmetric ({where}, within the symmetry tolerance {rtol:.2g}): "
            f"using its symmetric part ({name} + {name}')/2",
            RuntimeWarning,
            stacklevel=4,
        )
    return ((A + A.T) * 0.5).tocsr()


#: Largest magnitudes of K and M must lie in [1/SCALE_MAX, SCALE_MAX]: beyond, omega^2 =
#: K/M or the squares in norms and residuals overflow or underflow double precision.
SCALE_MAX = 1e100


def _check_scale(A: sp.csr_matrix, name: str) -> None:
    top = float(np.abs(A.data).max(initial=0.0))
    if top and not (1 / SCALE_MAX <= top <= SCALE_MAX):
        raise ModelError(
            f"the largest entry of {name} is {top:.3g}, outside [{1 / SCALE_MAX:.0e}, "
            f"{SCALE_MAX:.0e}]: eigenvalues and norms would overflow; rescale the units"
        )


@dataclass(frozen=True, eq=False)
class StructuralModel:
    """Second-order structural control model, Eq. (1) of the paper.

    Parameters
    ----------
    K, M : sparse matrix, shape (N, N)
        Stiffness and mass, symmetric. ``M`` may be lumped or consistent.
    C : sparse matrix, shape (N, N), optional
        Viscous damping.
    B0 : sparse matrix, shape (N, p), optional
        Input (actuator) influence matrix.
    S1, S2 : sparse matrix, shape (q, N), optional
        Displacement and velocity sensor matrices. If only one is given the other
        is taken as zero of the same shape.
    dof_nodes : array of int, shape (N,), optional
        Node id of each DOF (``-1`` where unknown).
    dof_dirs : sequence of str, shape (N,), optional
        Direction of each DOF (``"UX"``, ..., ``"RZ"``, or any short name).
    node_ids, node_coords : arrays, optional
        Node ids and their coordinates, shape (n_nodes,) and (n_nodes, 3).
    name : str
        A short name used in reports.
    symmetry_rtol : float
        Relative tolerance of the symmetry check of K, M and C: a larger
        ``max |A - A'| / max |A|`` is refused; a smaller non-zero one is removed, ``A``
        replaced by ``(A + A')/2`` (with a warning above round-off, 1e-12).

    Notes
    -----
    Matrices are converted to CSR, validated once here (square, same size,
    symmetric, finite, non-negative mass diagonal) and never mutated afterwards;
    derive variants with `dataclasses.replace`.
    """

    K: sp.csr_matrix
    M: sp.csr_matrix
    C: sp.csr_matrix | None = None
    B0: sp.csr_matrix | None = None
    S1: sp.csr_matrix | None = None
    S2: sp.csr_matrix | None = None
    dof_nodes: np.ndarray | None = None
    dof_dirs: tuple[str, ...] | None = None
    node_ids: np.ndarray | None = None
    node_coords: np.ndarray | None = None
    name: str = "model"
    symmetry_rtol: float = 1e-10

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        rtol = self.symmetry_rtol
        if isinstance(rtol, bool) or not isinstance(rtol, (int, float, np.floating, np.integer)):
            raise refuse("symmetry_rtol", f" must be a number, got {rtol!r}")
        if not (0 <= float(rtol) < 1):
            raise refuse("symmetry_rtol", f" must lie in [0, 1), got {rtol!r}")
        if not isinstance(self.name, str):
            raise ModelError(f"name must be a string, got {self.name!r}")
        for name, what in (("K", "stiffness"), ("M", "mass")):
            if getattr(self, name) is None:
                raise ModelError(f"{name}, the {what} matrix, is required")
        K = _as_csr(self.K, "K")
        if K.shape[0] != K.shape[1]:
            raise ModelError(f"K must be square, got shape {K.shape}")
        n = K.shape[0]
        if n == 0:
            raise ModelError("K is empty (0 DOF)")
        set_(self, "K", K)
        for name in ("M", "C"):
            A = getattr(self, name)
            if A is None:
                continue
            A = _as_csr(A, name)
            if A.shape != (n, n):
                raise ModelError(f"{name} has shape {A.shape}, but K has shape {(n, n)}")
            set_(self, name, A)
        for name in ("K", "M", "C"):
            A = getattr(self, name)
            if A is not None:
                set_(self, name, _symmetric(A, name, self.symmetry_rtol))
        K = self.K
        for name in ("K", "M"):
            _check_scale(getattr(self, name), name)
        dM = self.M.diagonal()
        if np.any(dM < 0):
            i = int(np.argmin(dM))
            raise ModelError(f"M has a negative diagonal entry {dM[i]:.3g} at DOF {i}")
        if not np.any(dM > 0):
            # massless DOF are fine (their rows are condensed), a model without mass is not:
            # a positive semi-definite M with a zero diagonal is zero
            raise ModelError(
                "M has no mass at all (its diagonal is zero): no DOF carries inertia, so the "
                "model has no finite natural frequency; check the mass matrix file"
            )
        dK = K.diagonal()
        if np.any(dK < 0):
            i = int(np.argmin(dK))
            raise ModelError(f"K has a negative diagonal entry {dK[i]:.3g} at DOF {i}")
        if self.B0 is not None:
            B0 = _as_csr(self.B0, "B0")
            if B0.shape[0] != n:
                raise ModelError(f"B0 has {B0.shape[0]} rows, but the model has {n} DOF")
            set_(self, "B0", B0)
        S1, S2 = self.S1, self.S2
        if S1 is not None:
            S1 = _as_csr(S1, "S1")
        if S2 is not None:
            S2 = _as_csr(S2, "S2")
        if S1 is None and S2 is not None:
            S1 = sp.csr_matrix(S2.shape)
        if S2 is None and S1 is not None:
            S2 = sp.csr_matrix(S1.shape)
        if S1 is not None:
            for name, S in (("S1", S1), ("S2", S2)):
                if S.shape[1] != n:
                    raise ModelError(f"{name} has {S.shape[1]} columns, but the model has {n} DOF")
            if S1.shape != S2.shape:
                raise ModelError(f"S1 has shape {S1.shape} but S2 has shape {S2.shape}")
        set_(self, "S1", S1)
        set_(self, "S2", S2)
        if self.dof_nodes is not None:
            nodes = np.asarray(self.dof_nodes, dtype=np.int64)
            if nodes.shape != (n,):
                raise ModelError(f"dof_nodes has shape {nodes.shape}, expected ({n},)")
            set_(self, "dof_nodes", nodes)
        if self.dof_dirs is not None:
            dirs = tuple(str(d) for d in self.dof_dirs)
            if len(dirs) != n:
                raise ModelError(f"dof_dirs has {len(dirs)} entries, expected {n}")
            set_(self, "dof_dirs", dirs)
        if self.node_coords is not None:
            xyz = np.asarray(self.node_coords, dtype=float)
            ids = np.asarray(self.node_ids if self.node_ids is not None else [], dtype=np.int64)
            if xyz.ndim != 2 or xyz.shape[0] != ids.shape[0]:
                raise ModelError("node_coords must have one row per entry of node_ids")
            set_(self, "node_coords", xyz)
            set_(self, "node_ids", ids)

    @property
    def n_dof(self) -> int:
        """Number of DOF, N."""
        return self.K.shape[0]

    @property
    def n_inputs(self) -> int:
        """Number of inputs p (columns of B0)."""
        return 0 if self.B0 is None else self.B0.shape[1]

    @property
    def n_outputs(self) -> int:
        """Number of outputs q (rows of S1 and S2)."""
        return 0 if self.S1 is None else self.S1.shape[0]

    @property
    def labels(self) -> tuple[str, ...]:
        """DOF labels ``"node:DIR"``; the index as a string where unknown."""
        return self.dof_labels(range(self.n_dof))

    def dof_labels(self, dofs: Iterable[int]) -> tuple[str, ...]:
        """The labels of some DOF (`labels` of those only: no string for every DOF)."""
        out = []
        for i in dofs:
            i = int(i)
            nd = -1 if self.dof_nodes is None else int(self.dof_nodes[i])
            d = self.dof_dirs[i] if self.dof_dirs else ""
            out.append(f"{nd}:{d}" if nd >= 0 else str(i))
        return tuple(out)

    def digest(self) -> str:
        """SHA-256 of ``K, M, C, B0, S1, S2``: what a ROM's stored FRF evidence holds for.

        Computed once per model (the matrices are not changed in place by partcb).
        """
        if "_digest" not in self.__dict__:
            h = hashlib.sha256()
            for name in ("K", "M", "C", "B0", "S1", "S2"):
                A = getattr(self, name)
                h.update(name.encode() + (b"-" if A is None else b"+"))
                if A is None:
                    continue
                A = sp.csr_matrix(A)
                if not A.has_canonical_format:
                    A = A.copy()
                    A.sum_duplicates()  # sorted indices, one entry per position
                h.update(np.asarray(A.shape, dtype=np.int64).tobytes())
                for a in (A.indptr, A.indices):
                    h.update(np.asarray(a, dtype=np.int64).tobytes())
                h.update(np.asarray(A.data, dtype=np.float64).tobytes())
            object.__setattr__(self, "_digest", h.hexdigest())
        return self.__dict__["_digest"]

    def with_(self, **changes) -> StructuralModel:
        """Return a validated copy with some fields replaced."""
        return dataclasses.replace(self, **changes)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse_dofs(model: StructuralModel, spec: str | Iterable[int | str]) -> np.ndarray:
    """Turn DOF given by index or ``node:direction`` label into sorted unique indices.

    Parameters
    ----------
    model : StructuralModel
    spec : str or iterable
        A comma-separated string (``"12,40,1203:UY"``) or a sequence of ints and labels.

    Returns
    -------
    ndarray of int
        Sorted unique DOF indices.
    """
    if isinstance(spec, str):
        items: Sequence = [s.strip() for s in spec.split(",") if s.strip()]
    else:
        items = list(spec)
    n = model.n_dof
    lookup: dict[str, int] | None = None
    out = []
    for item in items:
        if isinstance(item, (bool, np.bool_)):
            raise ModelError(f"a DOF is an index or a node:direction label, got {item!r}")
        if isinstance(item, str) and _is_number(item):  # "-1", "1.5": an index, not a label
            item = float(item)
        if isinstance(item, (float, np.floating)):
            if not float(item).is_integer():
                raise ModelError(f"DOF index {item!r} is not an integer")
            item = int(item)
        if isinstance(item, (int, np.integer)):
            i = int(item)
            if not 0 <= i < n:
                raise ModelError(f"DOF index {i} is out of range (the model has {n} DOF)")
            out.append(i)
            continue
        if lookup is None:
            lookup = {lab.upper(): k for k, lab in enumerate(model.labels)}
        key = str(item).upper()
        if key not in lookup:
            if model.dof_nodes is None:  # the label may be right: the model has none
                raise ModelError(
                    f"DOF label {item!r}: this model has no node labels (its files carry "
                    f"none); give DOF by index, 0..{n - 1}"
                )
            raise ModelError(f"unknown DOF label {item!r} (expected node:direction, e.g. 12:UX)")
        out.append(lookup[key])
    return np.unique(np.asarray(out, dtype=np.int64))


def retained_dofs(model: StructuralModel, extra: str | Iterable[int | str] = ()) -> np.ndarray:
    """The retained set ``d^s``: DOF of B0, S1, S2 plus designer-chosen DOF.

    Parameters
    ----------
    model : StructuralModel
    extra : str or iterable
        Additional DOF to retain, by index or label.

    Returns
    -------
    ndarray of int
        Sorted unique retained DOF indices.
    """
    parts = [parse_dofs(model, extra)]
    if model.B0 is not None:
        parts.append(np.unique(model.B0.tocoo().row))
    for S in (model.S1, model.S2):
        if S is not None:
            parts.append(np.unique(S.tocoo().col))
    return np.unique(np.concatenate(parts).astype(np.int64))


def collocated_outputs(model: StructuralModel) -> StructuralModel:
    """The one default of the outputs: where a model has inputs but no sensors, ``S1 = B0'``.

    Output i is then the displacement of input i's DOF (collocated, in the order of the
    columns of B0), so the static gain ``S1 K^-1 B0 = B0' K^-1 B0`` is symmetric positive
    (semi-)definite. `partcb.io.load_model` and the CLI (`partcb.check.default_io`) both
    apply it, so a model read from files gets the same outputs by either road.

    Parameters
    ----------
    model : StructuralModel

    Returns
    -------
    StructuralModel
        ``model`` itself if it has sensors (S1 or S2) or no inputs, else a copy with
        ``S1 = B0'`` (and ``S2 = 0``).
    """
    if model.B0 is None or model.S1 is not None:
        return model
    return model.with_(S1=sp.csr_matrix(model.B0.T))
