"""The one validation layer of options, shared by the Python API and the CLI.

Every public entry point (`partcb.reduce`, `ReducedModel.state_space`, `check_rom`,
`compare_model`, ...) checks its options here, and the CLI calls the same functions
before any work, so a bad value gives the same `ModelError` whichever way it came in.
Messages name the option by a field (`partcb.errors.option`) and the error carries it
(``error.param``): ``str(error)`` says the Python name, the CLI its flag.
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Sequence

import numpy as np

from .errors import ModelError, option

__all__ = [
    "refuse",
    "integer",
    "real",
    "choice",
    "mode_counts",
    "damping_ratios",
    "reduce_options",
]


def refuse(name: str, text: str) -> ModelError:
    """The `ModelError` of option ``name`` followed by ``text``, carrying ``error.param``.

    ``name`` is a Python parameter, perhaps indexed (``"n_modes[2]"``) or described
    (``"k_eig (modes compared)"``): the parameter is spelled by the interface showing
    the message (``--k (modes compared)`` in the CLI). Any other phrase (``"the FRF
    band [Hz]"``) is shown as it is, with no ``param``.
    """
    m = re.fullmatch(r"([A-Za-z_]\w*)(\[[^\]]*\])?( \(.*\))?", name)
    if m is None:
        return ModelError(f"{name}{text}")
    return ModelError(f"{option(m[1])}{m[2] or ''}{m[3] or ''}{text}", param=m[1])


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
        raise refuse(name, f" must be an integer, got {value!r}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise refuse(name, f" must be at least {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise refuse(name, f" must be at most {maximum}, got {v}")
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
        raise refuse(name, f" must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise refuse(name, f" must be finite, got {v}")
    bad_lo = lo is not None and (v <= lo if lo_open else v < lo)
    bad_hi = hi is not None and (v >= hi if hi_open else v > hi)
    if bad_lo or bad_hi:
        left = "-inf" if lo is None else f"{lo:g}"
        right = "inf" if hi is None else f"{hi:g}"
        opening = "(" if lo_open or lo is None else "["
        closing = ")" if hi_open or hi is None else "]"
        interval = f"{opening}{left}, {right}{closing}"
        raise refuse(name, f" must lie in {interval}, got {v:g}")
    return v


def choice(value, name: str, choices: Sequence[str]) -> str:
    """``value`` if it is one of ``choices`` (strings), else a `ModelError` listing them."""
    if not isinstance(value, str) or value not in choices:
        raise refuse(name, f" must be one of {', '.join(map(repr, choices))}; got {value!r}")
    return value


def mode_counts(n_modes, name: str = "n_modes") -> int | list[int] | None:
    """A mode count (one int) or one count per subdomain, each a non-negative int."""
    if n_modes is None:
        return None
    if isinstance(n_modes, str):
        raise refuse(name, f" must be an int or a sequence of ints, got {n_modes!r}")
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
        raise refuse(name, f" must be a number or a 1-D array of numbers, got {xi!r}")
    if n is not None and arr.size != n:
        raise refuse(name, f" has {arr.size} damping ratios, but there are {n} modes")
    v = arr.astype(float)
    if not np.all(np.isfinite(v)) or v.min(initial=0.0) < 0 or v.max(initial=0.0) >= 1:
        raise refuse(name, f": damping ratios must be finite and lie in [0, 1), got {xi!r}")
    return v


def reduce_options(options: dict) -> dict:
    """Check the options of `partcb.reduce` that the CLI also takes; the one rule for both.

    Only the keys present are checked (``None`` means "not given" where the option is
    optional). ``tol`` is the certified relative eigenvalue error of the refinement, in
    ``[0, 1)``: 0 (or None) is the paper's basis, not refined. ``max_steps >= 0``,
    ``n_target >= 1``, ``subdomains >= 1``, ``fmax_hz > 0``, ``fmax_factor > 0``,
    ``max_modes >= 0``, ``jobs >= 1``, ``out_of_core > 0`` (MB), ``sturm`` a bool.
    Together: ``fmax_factor`` and ``max_modes`` shape the band of ``fmax_hz`` and go with
    it; ``keep="certified"`` needs ``tol > 0``; ``n_target`` is at most the modes
    ``n_modes`` keeps.

    Parameters
    ----------
    options : dict
        Option name (the Python keyword) -> value.

    Returns
    -------
    dict
        The options with ``tol`` a float (None -> 0.0), counts as ints and ``n_modes``
        as `mode_counts` returns it.

    Raises
    ------
    ModelError
        One line naming the first bad option and its value; ``error.param`` is its name.
    """
    out = dict(options)
    if "tol" in out:
        tol = out["tol"]
        out["tol"] = 0.0 if tol is None else real(tol, "tol", lo=0.0, hi=1.0, hi_open=True)
    for key, lo in (("max_steps", 0), ("n_target", 1), ("subdomains", 1), ("max_modes", 0)):
        if out.get(key) is not None:
            out[key] = integer(out[key], key, minimum=lo)
    for key in ("fmax_hz", "fmax_factor"):
        if out.get(key) is not None:
            out[key] = real(out[key], key, lo=0.0, lo_open=True)
    if out.get("jobs") is not None:
        out["jobs"] = integer(out["jobs"], "jobs", minimum=1)
    mb = out.get("out_of_core")
    if mb is not None:
        if isinstance(mb, bool) or not isinstance(mb, numbers.Real) or not mb > 0:
            raise refuse("out_of_core", f" takes a positive budget in MB, got {mb!r}")
        out["out_of_core"] = real(mb, "out_of_core")  # finite
    if "sturm" in out and not isinstance(out["sturm"], (bool, np.bool_)):
        raise refuse("sturm", f" must be True or False, got {out['sturm']!r}")
    band = [k for k in ("fmax_factor", "max_modes") if out.get(k) is not None]
    if band and out.get("fmax_hz") is None:
        raise ModelError(
            " and ".join(map(option, band))
            + f" {'go' if len(band) > 1 else 'goes'} with {option('fmax_hz')}",
            param=band[0],
        )
    if out.get("keep") == "certified" and not out.get("tol"):
        raise ModelError(
            f"{option('keep', 'certified')} needs {option('tol')} > 0 (a refined, certified build)",
            param="keep",
        )
    if out.get("n_modes") is not None:
        out["n_modes"] = mode_counts(out["n_modes"])
        n_q = int(np.sum(out["n_modes"]))
        if out.get("n_target") is not None and out["n_target"] > n_q:
            # it would be cut to n_q without a word
            raise ModelError(
                f"{option('n_target', out['n_target'])}: {option('n_modes', out['n_modes'])} "
                f"keeps only {n_q} modal columns to certify",
                param="n_target",
            )
    return out
