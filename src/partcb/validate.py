"""The one validation layer of options, shared by the Python API and the CLI.

Every public entry point (`partcb.reduce`, `ReducedModel.state_space`, `check_rom`,
`compare_model`, ...) checks its options here, and the CLI calls the same functions
before any work, so a bad value gives the same `ModelError` whichever way it came in.
Messages name the option by its Python name; the CLI translates names to flags.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

from .errors import ModelError

__all__ = [
    "integer",
    "real",
    "choice",
    "mode_counts",
    "damping_ratios",
    "reduce_options",
]


def integer(value, name: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int, refusing bools, non-integral numbers and text.

    Raises
    ------
    ModelError
        If ``value`` is not an integer in ``[minimum, maximum]``.
    """
    ok = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if not ok and isinstance(value, (float, np.floating)) and float(value).is_integer():
        ok = True  # 10.0 from a JSON file or a numpy float array
    if not ok:
        raise ModelError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ModelError(f"{name} must be at least {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise ModelError(f"{name} must be at most {maximum}, got {v}")
    return v


def real(
    value,
    name: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """``value`` as a finite float inside the given bounds (open or closed).

    Raises
    ------
    ModelError
        If ``value`` is not a finite real number within the bounds.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ModelError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ModelError(f"{name} must be finite, got {v}")
    bad_lo = lo is not None and (v <= lo if lo_open else v < lo)
    bad_hi = hi is not None and (v >= hi if hi_open else v > hi)
    if bad_lo or bad_hi:
        left = "-inf" if lo is None else f"{lo:g}"
        right = "inf" if hi is None else f"{hi:g}"
        opening = "(" if lo_open or lo is None else "["
        closing = ")" if hi_open or hi is None else "]"
        interval = f"{opening}{left}, {right}{closing}"
        raise ModelError(f"{name} must lie in {interval}, got {v:g}")
    return v


def choice(value, name: str, choices: Sequence[str]) -> str:
    """``value`` if it is one of ``choices`` (strings), else a `ModelError` listing them."""
    if not isinstance(value, str) or value not in choices:
        raise ModelError(f"{name} must be one of {', '.join(map(repr, choices))}; got {value!r}")
    return value


def mode_counts(n_modes, name: str = "n_modes") -> int | list[int] | None:
    """A mode count (one int) or one count per subdomain, each a non-negative int."""
    if n_modes is None:
        return None
    if isinstance(n_modes, str):
        raise ModelError(f"{name} must be an int or a sequence of ints, got {n_modes!r}")
    if isinstance(n_modes, (Sequence, np.ndarray)):
        return [integer(v, f"{name}[{i}]", minimum=0) for i, v in enumerate(n_modes)]
    return integer(n_modes, name, minimum=0)


def damping_ratios(xi, n: int | None = None, name: str = "xi") -> float | np.ndarray:
    """Modal damping ratio(s): one number, or one per mode (``n`` of them), in ``[0, 1)``.

    Returns
    -------
    float or ndarray
        ``xi`` as given (a float, or a float array of length ``n``).
    """
    arr = np.asarray(xi) if not isinstance(xi, numbers.Real) else None
    if arr is None or arr.ndim == 0:
        return real(xi if arr is None else arr.item(), name, lo=0.0, hi=1.0, hi_open=True)
    if arr.dtype.kind not in "iuf" or arr.ndim != 1:
        raise ModelError(f"{name} must be a number or a 1-D array of numbers, got {xi!r}")
    if n is not None and arr.size != n:
        raise ModelError(f"{name} has {arr.size} damping ratios, but there are {n} modes")
    v = arr.astype(float)
    if not np.all(np.isfinite(v)) or v.min(initial=0.0) < 0 or v.max(initial=0.0) >= 1:
        raise ModelError(f"{name}: damping ratios must be finite and lie in [0, 1), got {xi!r}")
    return v


def reduce_options(options: dict, names: dict[str, str] | None = None) -> dict:
    """Check the options of `partcb.reduce` that the CLI also takes; the one rule for both.

    Only the keys present are checked (``None`` means "not given" where the option is
    optional). ``tol`` is the certified relative eigenvalue error of the refinement, in
    ``[0, 1)``: 0 (or None) is the paper's basis, not refined. ``max_steps >= 0``,
    ``n_target >= 1``, ``subdomains >= 1``, ``fmax_hz > 0``, ``fmax_factor > 0``,
    ``max_modes >= 0``, ``sturm`` a bool.

    Parameters
    ----------
    options : dict
        Option name (the Python keyword) -> value.
    names : dict, optional
        How messages name an option (the CLI passes its flags, ``{"tol": "--tol"}``);
        default the Python keyword.

    Returns
    -------
    dict
        The options with ``tol`` a float (None -> 0.0) and counts as ints.

    Raises
    ------
    ModelError
        One line naming the first bad option and its value.
    """
    names = names or {}
    out = dict(options)

    def name(key: str) -> str:
        return names.get(key, key)

    if "tol" in out:
        tol = out["tol"]
        out["tol"] = 0.0 if tol is None else real(tol, name("tol"), lo=0.0, hi=1.0, hi_open=True)
    for key, lo in (("max_steps", 0), ("n_target", 1), ("subdomains", 1), ("max_modes", 0)):
        if out.get(key) is not None:
            out[key] = integer(out[key], name(key), minimum=lo)
    for key in ("fmax_hz", "fmax_factor"):
        if out.get(key) is not None:
            out[key] = real(out[key], name(key), lo=0.0, lo_open=True)
    if "sturm" in out and not isinstance(out["sturm"], (bool, np.bool_)):
        raise ModelError(f"{name('sturm')} must be True or False, got {out['sturm']!r}")
    return out
