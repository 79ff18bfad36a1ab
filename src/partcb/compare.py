"""Rival reductions side by side, and a closed-loop check: ``partcb compare``.

Every method is reached by the same `partcb.methods.reduce` call and judged by the
same metrics against the same reference (the complete model in modal form, DS-N with
all modes, every mode damped by the same modal ratio ``xi``):

- eigenvalues, one rule for every method: each of the ROM's lowest ``k`` eigenvalues
  ``omega*^2`` (balanced truncation: ``|lambda|^2`` of its poles) is matched one-to-one
  (Hungarian, on log frequency) to a mode of the complete model (`partcb.metrics.match_modes`); the
  relative ``omega^2`` error and the MAC of the expanded modes (second-order ROMs
  only) are taken against the matched modes. Second-order ROMs also report the error
  by index (ROM mode ``j`` vs full mode ``j``), which also flags missing modes;
- step and impulse responses at the sensors (analytic Duhamel per mode for
  second-order ROMs, exact zero-order-hold stepping for a first-order ROM): maximum
  error and the paper's cumulative error ``eps = int |y - y_ref| dt``, normalised by
  ``max |y_ref|`` (and ``T_f`` for ``eps``);
- actuator-to-sensor FRF on sampled frequencies: relative H-infinity error
  ``max_w sigma(H - H_ref) / max_w sigma(H_ref)`` and relative H2 error
  ``||G - G_ref||_2 / ||G_ref||_2`` (`partcb.metrics.h2_inner`; strictly proper, damped);
- closed loop: an LQG controller designed on the ROM, closed on the complete model
  (`partcb.lqg.closed_loop_check`); spillover is judged on the full modes no ROM pole is matched
  to (the same `partcb.metrics.match_modes` rule);
- certificates, at any size (no reference needed): the H-infinity over the band of the
  certified FRF error bound (`partcb.frfbound`) and the small-gain verdict that the same
  LQG controller stabilises the complete model (`partcb.smallgain`; ``certified_stable``
  False means "not proved");
- reduced size, build time and peak Python-heap memory (``tracemalloc``).

The grid runner `compare_model` loops over methods and sizes; `compare_paper` runs it
on the paper's truss; `partcb.report.write_outputs` writes ``compare.json``,
``compare.md`` and PNGs.
"""

from __future__ import annotations

import time
import tracemalloc
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .errors import ModelError, PartcbError, require
from .io.common import jsonable
from .linalg import factorize
from .lqg import LQG_ERRORS, LQGWeights, closed_loop_check, failed_loop, full_lqg_cost
from .methods import METHOD_NAMES, get_method, reduce
from .methods.modal import DEFAULT_XI
from .metrics import (
    Reference,
    check_xi,
    eigen_metrics,
    frf_metrics,
    reference,
    response_metrics,
    rom_frf,
    rom_response,
)
from .model import StructuralModel, parse_dofs, retained_dofs
from .partition import Partition
from .report import runs_table, write_outputs
from .rom import ROM, StateSpaceROM
from .smallgain import certify_loop
from .validate import integer, real

__all__ = [
    "METHODS",
    "CompareSettings",
    "check_methods",
    "check_sizes",
    "evaluate",
    "method_options",
    "paper_split",
    "compare_model",
    "compare_paper",
]


#: Methods in the order they are reported (`partcb.methods.METHODS`).
METHODS = METHOD_NAMES


#: Largest complete model (DOF) an LQG controller is also designed on (for J / J_full).
FULL_DESIGN_MAX_DOF = 500


# ------------------------------------------------------------------- one run
def evaluate(
    model: StructuralModel,
    rom: ROM,
    ref: Reference,
    *,
    k_eig: int = 10,
    weights: LQGWeights | None = None,
    J_full: float | None = None,
    closed_loop: bool = True,
) -> dict:
    """Every metric of one ROM (see the module docstring). Keys with arrays start with ``_``."""
    out = {"size": int(rom.n_r)}
    out.update(eigen_metrics(rom, ref, model, k_eig))
    out.update(response_metrics(rom, ref))
    out.update(frf_metrics(rom, ref))
    if closed_loop:
        cl = closed_loop_check(rom.state_space(ref.xi), ref, weights=weights, J_full=J_full)
        out["_poles"] = cl.pop("poles")
        out.update(cl)
        # the same controller certified on the complete model by the small-gain theorem
        out.update(
            certify_loop(
                model, rom, xi=ref.xi, g0=ref.g0, weights=weights or LQGWeights(), omega=ref.omega
            )
        )
    return out


# ---------------------------------------------------------------- the grid
def paper_split(n_r: int, n_s: int = 4) -> list[int] | None:
    """The paper's mode split at size ``N_r``: ``n_1q = round((N_r - n_s) / 3)``, ``n_2q`` rest.

    The paper's SRM34 is ``n_1q = 10, n_2q = 20, n_2s = 4``: a third of the modes to
    subdomain 1 (no actuators), two thirds to subdomain 2. None if ``N_r < n_s``.
    """
    if n_r < n_s:
        return None
    n1 = round((n_r - n_s) / 3)
    return [n1, n_r - n_s - n1]


def method_options(
    method: str,
    size: int,
    model: StructuralModel,
    *,
    partition: Partition | None,
    retained: np.ndarray,
    split: Callable[[int], list[int] | None] | None = None,
    solver: str = "auto",
) -> dict | str:
    """``reduce`` keyword arguments of ``method`` at size ``size``, or why it does not apply.

    Returns
    -------
    dict or str
        Options for `partcb.methods.reduce`, or a reason (str) when the method has no
        model of that size (then it is left out of the results, not faked).

    Notes
    -----
    Sizes in DOF; each method's rule is its ``Method.size_options``
    (`partcb.methods.sizes`): modal and modal_static keep ``size`` vectors; Guyan exists
    only at ``size = n_s``; the partitioned method keeps the ``n_s`` retained DOF and
    ``size - n_s`` modes split by ``split`` (default: the lowest fixed-interface modes
    over all subdomains, `partcb.methods.budget.budget_total`); Craig-Bampton keeps the
    interface and retained DOF and ``size - n_interface - n_s`` modes chosen the same
    lowest-first way; balanced truncation keeps ``2 size`` states.
    """
    m = get_method(method)
    if size > model.n_dof:
        return f"size {size} > N = {model.n_dof}"
    if m.needs_partition and partition is None:
        return "needs a partition"
    return m.size_options(
        size, model, partition=partition, retained=retained, split=split, solver=solver
    )


def _timed_reduce(model, method, xi, solver, options) -> tuple[ROM, float, float]:
    opts = dict(options, solver=solver)
    if get_method(method).first_order:  # its damping is built into the ROM
        opts["xi"] = xi
    tracemalloc.start()
    try:
        t0 = time.perf_counter()
        rom = reduce(model, method, **opts)
        build_s = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return rom, build_s, peak / 2**20


def check_sizes(sizes: Sequence[int], n_dof: int, name: str = "sizes") -> list[int]:
    """Reduced sizes of a comparison: a non-empty list of ints in ``1..n_dof - 1``."""
    if isinstance(sizes, (str, int)) or not len(sizes):
        raise ModelError(f"{name} must be a non-empty list of reduced sizes, got {sizes!r}")
    out = [
        integer(
            s, f"{name}: a reduced size of this {n_dof}-DOF model", minimum=1, maximum=n_dof - 1
        )
        for s in sizes
    ]
    _no_repeats(out, name)
    return out


def check_methods(methods: Sequence[str], name: str = "methods") -> list[str]:
    """Methods of a comparison: a non-empty list of distinct names from `METHODS`."""
    if isinstance(methods, str) or not len(methods):
        raise ModelError(f"{name} must be a non-empty list of method names, got {methods!r}")
    for m in methods:
        if m not in METHODS:
            raise ModelError(f"unknown method {m!r}; known: {', '.join(METHODS)}")
    _no_repeats(list(methods), name)
    return list(methods)


def _no_repeats(items: Sequence, name: str) -> None:
    # a repeat would run (and report) the same ROM twice, as if it were another one
    seen = set()
    for x in items:
        if x in seen:
            raise ModelError(f"{name}: {x} is given twice")
        seen.add(x)


@dataclass(frozen=True)
class CompareSettings:
    """Settings of a comparison (recorded in ``compare.json``)."""

    xi: float = DEFAULT_XI
    k_eig: int = 10
    t_final: float | None = None
    n_t: int = 1001
    band_modes: int = 10
    weights: LQGWeights = field(default_factory=LQGWeights)
    #: Modes of the reference of a model above `COMPARE_MAX_DOF` DOF (default:
    #: ``max(40, 2 max(sizes), 4 k_eig)``).
    n_ref: int | None = None

    def __post_init__(self) -> None:
        check_xi(self.xi)
        integer(self.k_eig, "k_eig (modes compared)", minimum=1)
        if self.t_final is not None:
            real(self.t_final, "t_final (the response window [s])", lo=0.0, lo_open=True)
        integer(self.n_t, "n_t (time samples)", minimum=2)
        integer(self.band_modes, "band_modes", minimum=1)
        if not isinstance(self.weights, LQGWeights):
            raise ModelError(f"weights must be LQGWeights, got {self.weights!r}")


def compare_model(
    model: StructuralModel,
    sizes: Sequence[int],
    *,
    partition: Partition | None = None,
    retained: np.ndarray | None = None,
    methods: Sequence[str] = METHODS,
    split: Callable[[int], list[int] | None] | None = None,
    settings: CompareSettings | None = None,
    solver: str = "auto",
    progress: Callable | None = None,
) -> dict:
    """Run every method at every size and measure it against the complete model.

    Parameters
    ----------
    model : StructuralModel
        With B0 and S1/S2. Up to `COMPARE_MAX_DOF` DOF the reference is the dense
        eigen-decomposition; above, a modal + static-correction reference whose own
        error is reported (`partcb.metrics.reference`). A C is replaced by the modal
        damping ``settings.xi`` (the same damping for every method).
    sizes : sequence of int
        Reduced sizes N_r (DOF; a first-order ROM of size N_r has 2 N_r states).
    partition : Partition, optional
        Subdomains of the partitioned and Craig-Bampton methods.
    retained : ndarray of int, optional
        Retained DOF (default: DOF of B0, S1, S2).
    methods : sequence of str
        Subset of `METHODS`.
    split : callable, optional
        ``split(N_r) -> per-subdomain mode counts`` of the partitioned method
        (default: the lowest fixed-interface modes over all subdomains).
    settings : CompareSettings, optional
    solver : str
        Factorization back end of every method.
    progress : callable, optional
        Wraps the run loop (e.g. ``tqdm``).

    Returns
    -------
    dict
        ``runs`` (list of JSON-ready dicts, one per method and size that applies),
        ``skipped`` (method, size, reason), ``settings``, ``reference`` (summary),
        ``table`` (markdown) and ``_curves`` (arrays for the plots; not JSON).
    """
    import scipy.sparse as sp

    factorize(sp.identity(2, format="csr"), solver=solver)  # load the back end before timing

    settings = settings or CompareSettings()
    damping_note = "modal damping xi on every mode of every model"
    if model.C is not None:
        # second-order ROMs carry modal damping in their state space: so that every
        # method sees the same damping, the model's C is replaced by modal damping
        model = model.with_(C=None)
        damping_note += " (the model's C is ignored)"
    retained = retained_dofs(model) if retained is None else parse_dofs(model, retained)
    sizes = check_sizes(sizes, model.n_dof)
    methods = check_methods(methods)
    for m in map(get_method, methods):  # load optional packages before any timing
        if m.requires:
            require(m.requires, m.requires, m.title)
    ref = reference(
        model,
        xi=settings.xi,
        t_final=settings.t_final,
        n_t=settings.n_t,
        band_modes=settings.band_modes,
        n_modes=settings.n_ref or max(40, 2 * max(int(s) for s in sizes), 4 * settings.k_eig),
        solver=solver,
    )
    J_full = J_full_note = None
    if ref.ss[0].shape[0] <= 2 * FULL_DESIGN_MAX_DOF:
        try:
            J_full = full_lqg_cost(ref, settings.weights)
        except LQG_ERRORS as exc:
            J_full_note = failed_loop(exc)["closed_loop_note"]
    runs, skipped = [], []
    curves: dict = {"omega": ref.omega, "H_ref": ref.H, "t": ref.t, "y_ref": ref.y_step}
    curves.update(frf={}, step={}, poles={})
    curves["poles_open"] = ref.poles
    jobs = [(m, int(s)) for s in sizes for m in methods]
    loop = progress(jobs, desc="methods x sizes", unit="ROM") if progress else jobs
    for method, size in loop:
        opts = method_options(
            method,
            size,
            model,
            partition=partition,
            retained=retained,
            split=split,
            solver=solver,
        )
        if isinstance(opts, str):
            skipped.append({"method": method, "size": size, "reason": opts})
            continue
        try:
            rom, build_s, peak_mb = _timed_reduce(model, method, settings.xi, solver, opts)
        except PartcbError as exc:
            skipped.append({"method": method, "size": size, "reason": str(exc)})
            continue
        r = evaluate(model, rom, ref, k_eig=settings.k_eig, weights=settings.weights, J_full=J_full)
        poles = r.pop("_poles")
        r = {"method": method, **r, "build_s": build_s, "peak_mb": peak_mb}
        if isinstance(rom, StateSpaceROM):
            r["states"] = int(rom.n_states)
            r["hsv_discarded_sum"] = rom.info["hsv_discarded_sum"]
        if get_method(method).needs_partition:  # the mode split over the subdomains
            r["n_modes"] = rom.info["n_modes"]
        if "refine" in rom.info:
            r["refine_steps"] = rom.info["refine"]["steps"]
            r["refine_converged"] = rom.info["refine"]["converged"]
        if getattr(rom, "error_bound", None) is not None:
            r["error_bound_max_k"] = float(np.max(rom.error_bound[: settings.k_eig]))
        if "n_interface" in rom.info:
            r["n_interface"] = rom.info["n_interface"]
        runs.append(r)
        curves["frf"][(method, size)] = rom_frf(rom, ref.omega, ref.xi)
        curves["step"][(method, size)] = rom_response(rom, ref.t, "step", ref.xi)
        curves["poles"][(method, size)] = poles
    if not runs:  # an empty report is no answer
        why = "; ".join(f"{s['method']} at {s['size']}: {s['reason']}" for s in skipped[:3])
        raise ModelError(
            f"no method has a reduced model of the sizes asked for ({why}"
            + (" ...)" if len(skipped) > 3 else ")")
        )
    return {
        "model": {"name": model.name, "n_dof": model.n_dof, "n_retained": int(retained.size)},
        "settings": jsonable(asdict(settings)),
        "reference": {
            "omega2_lowest": ref.omega2[: settings.k_eig].tolist(),
            "band_rad_s": [float(ref.omega[0]), float(ref.omega[-1])],
            "t_final_s": float(ref.t[-1]),
            "h2": ref.h2,
            "g0": ref.g0,
            "J_full": J_full,
            "J_full_note": J_full_note,
            "damping": damping_note,
            "kind": ref.kind,
            "own_error": ref.own_error,
            "closed_loop_on": (
                "the complete model"
                if ref.kind == "dense"
                else f"the {ref.omega2.size}-mode reference (its static part not in the loop)"
            ),
        },
        "runs": runs,
        "skipped": skipped,
        "table": runs_table(runs),
        "_curves": curves,
    }


def compare_paper(
    sizes: Sequence[int] = (4, 10, 34),
    out: str | Path | None = None,
    plots: bool = True,
    *,
    settings: CompareSettings | None = None,
    solver: str = "auto",
    methods: Sequence[str] = METHODS,
    progress: Callable | None = None,
    **truss_options,
) -> dict:
    """Every method on the paper's truss at the given sizes.

    The partitioned method at size N_r keeps the ``n_2s = 4`` actuator DOF and splits
    the ``N_r - 4`` modes as the paper (`paper_split`: SRM34 = 10 + 20 + 4). The
    response window is the paper's ``T_f = 0.1 s`` (Fig. 5).

    Parameters
    ----------
    sizes : sequence of int
    out : path, optional
        Folder for ``compare.json``, ``compare.md`` and the plots (nothing written if None).
    plots : bool
        Write the PNG plots (with ``out``).
    settings : CompareSettings, optional
    solver : str
        Factorization back end.
    methods : sequence of str
        Subset of `METHODS`.
    **truss_options
        Passed to `partcb.truss.paper_truss` (``bay``, ``width``, ...).

    Returns
    -------
    dict
        As `compare_model`; ``table`` is the markdown table, ``runs`` the runs.
    """
    from .truss import paper_truss

    pt = paper_truss(**truss_options)
    settings = settings or CompareSettings(t_final=0.1)
    part = Partition.from_sets(pt.subdomains, pt.model.n_dof)
    res = compare_model(
        pt.model,
        sizes,
        partition=part,
        retained=pt.actuator_dofs,
        split=lambda n: paper_split(n, pt.actuator_dofs.size),
        methods=methods,
        settings=settings,
        solver=solver,
        progress=progress,
    )
    if out is not None:
        res["files"] = write_outputs(res, out, plots)
    return res
