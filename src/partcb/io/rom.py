"""ROM files: `save_rom` writes a reduced model with its state space, `load_rom` reads it."""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError, ModelFileError, require
from .common import FORMAT_KEY, atomic, extension, jsonable
from .formats import read_file
from .mat import write_mat5
from .npz import write_npz

__all__ = ["ROM_FORMATS", "RomFile", "save_rom", "load_rom"]

#: Formats a ROM file can have.
ROM_FORMATS = ("npz", "mat")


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
        control = require("control", "control", "python-control state-space models")
        return control.ss(self.A, self.B, self.C, self.D)


# Fields of a ROM file: name -> kind ("matrix", "vector", "ivector", "labels", "str", "opt").
_ROM_MATRICES = ("K_red", "M_red", "A", "B", "C", "D")
_ROM_OPTIONAL = ("B_red", "C_red", "S1_red", "S2_red", "Phi", "T")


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
        Result of `partcb.methods.reduce`.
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
    target = Path(path).expanduser()
    fmt = extension(target).lstrip(".")
    if fmt not in ROM_FORMATS:
        raise ModelFileError(
            f"{target}: cannot write format {fmt or '(no extension)'!r}; "
            f"expected one of {', '.join(ROM_FORMATS)}"
        )
    if include_T and rom.T is None:
        raise ModelError("include_T: this reduced model was built without keeping T (keep_T)")
    try:
        text = json.dumps(jsonable(settings or {}), sort_keys=True)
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
    with atomic(target) as tmp:
        if fmt == "npz":
            write_npz(tmp, variables, "rom")
        else:
            variables["partcb_format"] = "rom"
            write_mat5(tmp, variables)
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
    ext = extension(p)
    if ext.lstrip(".") not in ROM_FORMATS:
        raise ModelFileError(f"{p}: a ROM file is .npz or .mat, not {ext or '(no extension)'!r}")
    p, contents = read_file(p)
    kind = contents.get(FORMAT_KEY)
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
