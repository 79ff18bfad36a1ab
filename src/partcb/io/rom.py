"""ROM files: `save_rom` writes a reduced model with its state space, `load_rom` reads it.

One ROM type in memory and on disk: `load_rom` returns the `partcb.rom.ReducedModel`
(second order) or `partcb.rom.StateSpaceROM` (first order) that was saved.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..errors import ModelError, ModelFileError, option
from ..linalg import fix_signs
from ..rom import ROM, ReducedModel, StateSpaceROM
from .common import FORMAT_KEY, atomic, extension, jsonable
from .formats import read_file
from .mat import write_mat5
from .npz import write_npz

__all__ = ["ROM_FORMATS", "save_rom", "load_rom"]

#: Formats a ROM file can have.
ROM_FORMATS = ("npz", "mat")


# ------------------------------------------------------------------------ ROM files
# Matrices of every ROM file, of second-order ones, and optional ones.
_SS_MATRICES = ("A", "B", "C", "D")
_ROM_MATRICES = ("K_red", "M_red")
_ROM_OPTIONAL = ("B_red", "C_red", "S1_red", "S2_red", "Phi", "T")

# The "form" variable of a first-order ROM file (second-order files have none).
_FIRST_ORDER = "first_order"


def save_rom(
    rom: ROM,
    path: str | os.PathLike,
    *,
    xi: float | np.ndarray | None = None,
    include_T: bool = False,
    settings: dict | None = None,
) -> Path:
    """Write a reduced model, with its modal state-space (Eq. 18), to ``.npz`` or ``.mat``.

    Parameters
    ----------
    rom : ReducedModel or StateSpaceROM
        Result of `partcb.methods.reduce`.
    path : str or path-like
        ``.npz`` (no pickles; read back with `load_rom`) or ``.mat`` (MATLAB v5).
    xi : float or ndarray, shape (N_r,), optional
        Modal damping ratio(s) of the state-space ``A`` matrix (default: ``rom.xi``;
        not used for a first-order ROM, whose damping is in its ``A``).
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
    ``n_full``, ``settings``, ``error_bound`` (the certified relative eigenvalue error
    of every reduced eigenvalue, same order as ``eigenvalues``, where it was computed)
    and, if asked, ``T``; a ROM built with ``evidence=True`` also stores its FRF
    residual data (``residual_*``, the arrays of `partcb.frfbound.ResidualData`, and
    ``residual_meta``, JSON). A first-order ROM stores ``A, B, C,
    D``, ``eigenvalues`` (``|lambda|^2`` of its poles), ``method``, ``n_full``,
    ``settings``, its ``info`` (JSON) and ``form = "first_order"``.
    """
    target = Path(path).expanduser()
    fmt = extension(target).lstrip(".")
    if fmt not in ROM_FORMATS:
        raise ModelFileError(
            f"{target}: cannot write format {fmt or '(no extension)'!r}; "
            f"expected one of {', '.join(ROM_FORMATS)}"
        )
    try:
        text = json.dumps(jsonable(settings or {}), sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"settings cannot be stored as JSON: {exc}") from None
    if isinstance(rom, StateSpaceROM):
        if include_T:
            raise ModelError("include_T: a first-order ROM has no basis T")
        variables = _first_order_variables(rom, text)
    else:
        variables = _second_order_variables(rom, text, rom.xi if xi is None else xi, include_T)
    with atomic(target) as tmp:
        if fmt == "npz":
            write_npz(tmp, variables, "rom")
        else:
            variables["partcb_format"] = "rom"
            write_mat5(tmp, variables)
    return target


def _first_order_variables(rom: StateSpaceROM, settings: str) -> dict[str, Any]:
    return {
        "A": rom.A,
        "B": rom.B,
        "C": rom.C,
        "D": rom.D,
        "eigenvalues": rom.omega2,
        "method": str(rom.method),
        "n_full": np.asarray(rom.n_full, dtype=np.int64),
        "settings": settings,
        "info": json.dumps(jsonable(rom.info), sort_keys=True),
        "form": _FIRST_ORDER,
    }


def _second_order_variables(
    rom: ReducedModel, settings: str, xi: float | np.ndarray, include_T: bool
) -> dict[str, Any]:
    if include_T and rom.T is None:
        raise ModelError("include_T: this reduced model was built without keeping T (keep_T)")
    text = settings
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
    if rom.error_bound is not None:
        variables["error_bound"] = np.asarray(rom.error_bound, dtype=float)
    if rom.residuals is not None:
        variables.update(_residual_variables(rom.residuals))
    return variables


# The FRF evidence of a ROM built with evidence=True (`partcb.frfbound.ResidualData`):
# its arrays as residual_<field>, the rest (and every array's shape) as JSON.
_RESIDUAL = "residual_"


def _residual_variables(d) -> dict[str, Any]:
    out: dict[str, Any] = {}
    meta: dict[str, Any] = {"shapes": {}}
    for f in dataclasses.fields(d):
        v = getattr(d, f.name)
        if isinstance(v, np.ndarray):
            out[_RESIDUAL + f.name] = np.asarray(v, dtype=float)
            meta["shapes"][f.name] = list(v.shape)
        elif f.name == "spectrum":
            meta["spectrum"] = {**dataclasses.asdict(v), "lower": v.lower.tolist(),
                                "upper": v.upper.tolist()}  # fmt: skip
        else:
            meta[f.name] = v
    out[_RESIDUAL + "meta"] = json.dumps(jsonable(meta), sort_keys=True)
    return out


def _residuals(contents, p):
    """The stored `ResidualData` of a ROM file, or None."""
    from ..frfbound import ResidualData, Spectrum

    raw = contents.get(_RESIDUAL + "meta")
    if raw is None:
        return None
    try:
        meta = json.loads(str(raw))
        shapes = meta.pop("shapes")
        arrays = {k: np.asarray(contents[_RESIDUAL + k], dtype=float).reshape(shape)
                  for k, shape in shapes.items()}  # fmt: skip
        spec = meta.pop("spectrum")
        spectrum = Spectrum(np.asarray(spec.pop("lower"), dtype=float).ravel(),
                            np.asarray(spec.pop("upper"), dtype=float).ravel(), **spec)  # fmt: skip
        return ResidualData(**arrays, **meta, spectrum=spectrum)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{p}: the stored FRF evidence is corrupt ({exc})") from None


def load_rom(path: str | os.PathLike) -> ROM:
    """Read a reduced model written by `save_rom`.

    Parameters
    ----------
    path : str or path-like
        A ``.npz`` or ``.mat`` ROM file.

    Returns
    -------
    ReducedModel or StateSpaceROM
        What was saved; ``info["settings"]`` holds the recorded settings, ``xi`` the
        damping of the stored state space.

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
        raise ModelFileError(
            f"{p}: is {what} (no ROM marker); models go to "
            f"{option('model', python='load_model')}, ROM files to "
            f"{option('rom', python='load_rom')}"
        )
    first = contents.get("form") == _FIRST_ORDER
    required = (*_SS_MATRICES, "eigenvalues", "n_full")
    if not first:
        required += (*_ROM_MATRICES, "retained")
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

    def text(key: str) -> dict:
        raw = contents.get(key, "{}")
        try:
            out = json.loads(raw) if isinstance(raw, str) else {}
        except json.JSONDecodeError as exc:
            raise ModelFileError(f"{p}: {key} is not valid JSON ({exc})") from None
        return out if isinstance(out, dict) else {}

    A, B, C, D = (mat(k) for k in _SS_MATRICES)
    eig = vec("eigenvalues", float)
    n_full = int(vec("n_full", np.int64)[0])
    method = str(contents.get("method", ""))
    n = eig.size
    ns = A.shape[0] if first else 2 * n  # states
    ok = (
        A.shape == (ns, ns)
        and B.shape[0] == ns
        and C.shape[1] == ns
        and D.shape == (C.shape[0], B.shape[1])
    )
    if not first:
        fields = {k: mat(k) for k in _ROM_MATRICES}
        ok = ok and fields["K_red"].shape == (n, n) and fields["M_red"].shape == (n, n)
    if not ok:
        raise ModelFileError(
            f"{p}: inconsistent ROM shapes (A {A.shape}, B {B.shape}, C {C.shape}, "
            f"D {D.shape}, {eig.size} eigenvalues)"
        )
    settings = text("settings")
    if first:
        info = {**text("info"), "settings": settings}
        return StateSpaceROM(method, A, B, C, D, eig, n_full, info)
    for k in _ROM_OPTIONAL:
        fields[k] = mat(k) if k in contents else None
    if fields["Phi"] is None:  # older files: the reduced eigenvectors are Eq. 15's
        fields["Phi"] = fix_signs(sla.eigh(fields["K_red"], fields["M_red"])[1])
    xi = np.asarray(contents.get("xi", 0.0), dtype=float)
    xi_val: float | np.ndarray = float(xi.ravel()[0]) if xi.size == 1 else xi.ravel()
    labels = contents.get("retained_labels", [])
    labels = [labels] if isinstance(labels, str) else list(labels)
    retained = vec("retained", np.int64)
    if len(labels) != retained.size:
        labels = [str(i) for i in retained]
    bound = vec("error_bound", float) if "error_bound" in contents else None
    if bound is not None and bound.size != eig.size:
        raise ModelFileError(
            f"{path}: error_bound has {bound.size} entries for {eig.size} eigenvalues"
        )
    return ReducedModel(
        method=method,
        omega2=eig,
        retained=retained,
        labels=tuple(labels),
        n_full=n_full,
        info={"settings": settings},
        xi=xi_val,
        error_bound=bound,
        residuals=_residuals(contents, p),
        **fields,
    )
