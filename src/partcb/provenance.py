"""What a reduction was given and what it did: the ROM's provenance record and summary.

`partcb reduce` stores `provenance` in the ROM file (``settings``, read back as
``rom.info["settings"]``) and prints `io_summary` and `rom_summary`; a Python caller of
`partcb.reduce` gets the same record and the same lines from the same functions::

    rom = partcb.reduce(model, n_modes=40)
    record = provenance(rom, model=model, xi=0.02)
    save_rom(rom, "rom.npz", xi=0.02, settings=record)
    print(rom_summary(rom))
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .model import StructuralModel
from .mpi.memory import peak_rss_mb
from .partition import Partition, partition_report

__all__ = [
    "collocated",
    "io_summary",
    "factorization_line",
    "provenance",
    "rom_summary",
    "frequency_list",
]


def collocated(model: StructuralModel) -> bool:
    """Whether the outputs are the displacements at the inputs (``S1 = B0'``, no ``S2``)."""
    B0, S1, S2 = model.B0, model.S1, model.S2
    if B0 is None or S1 is None or S1.shape != B0.T.shape or S2.nnz:
        return False
    return (S1 != B0.T).nnz == 0


def io_summary(
    model: StructuralModel,
    retained: np.ndarray,
    *,
    default_inputs: bool = False,
    default_outputs: bool = False,
) -> str:
    """Two lines: the model's size, inputs and outputs, and the retained DOF.

    Parameters
    ----------
    model : StructuralModel
        The model reduced (with its inputs and outputs, `partcb.check.default_io`).
    retained : ndarray of int
        Its retained DOF.
    default_inputs, default_outputs : bool
        The inputs are unit forces at the retained DOF, the outputs ``S1 = B0'``: the
        defaults, not given by the user (said, so that nobody mistakes them for data).
    """
    retained = np.asarray(retained)
    shown = ", ".join(model.dof_labels(retained[:12])) + (" ..." if retained.size > 12 else "")
    return (
        f"model {model.name}: {model.n_dof} DOF, {model.n_inputs} inputs"
        + (" (unit forces at the retained DOF)" if default_inputs else "")
        + f", {model.n_outputs} outputs"
        + (" (collocated: S1 = B0', the displacements at the inputs)" if default_outputs else "")
        + f"\nretained: {retained.size} DOF ({shown})"
    )


def factorization_line(
    model: StructuralModel, retained: np.ndarray, solver: str = "auto", *, out_of_core: bool = False
) -> str:
    """What the build is about to factor: ``K_oo``'s size, the back end (and its ranks)."""
    from .linalg import DISTRIBUTED_NAMES, resolve_solver
    from .mpi import launcher_size

    solver = resolve_solver(solver)
    ranks = f" on {launcher_size()} MPI rank(s)" if solver in DISTRIBUTED_NAMES else ""
    return f"factorizing K_oo: {model.n_dof - np.asarray(retained).size} DOF, {solver}{ranks}" + (
        ", out of core" if out_of_core else ""
    )


def provenance(
    rom,
    *,
    model: StructuralModel | None = None,
    partition: Partition | Mapping | None = None,
    xi: float | Sequence[float] | np.ndarray = 0.0,
    files: Mapping[str, str] | None = None,
    default_inputs: bool = False,
    default_outputs: bool = False,
    free_free: str = "auto",
    tol: float | None = None,
    out_of_core_mb: float | None = None,
    times: Mapping[str, float] | None = None,
    command: str = "reduce",
) -> dict:
    """The record of how ``rom`` was made, for ``save_rom(..., settings=)``.

    Parameters
    ----------
    rom : ReducedModel
        The result of `partcb.reduce`; its ``info`` gives the budget, the back end, the
        free-free handling, the refinement and the build's stage times.
    model : StructuralModel, optional
        The model reduced (needed only to describe a `Partition`).
    partition : Partition or dict, optional
        The partition, or its `partcb.partition.partition_report`.
    xi : float or array_like
        The modal damping ratio(s) of the state-space ``A``.
    files : dict, optional
        The files read: option name (``"stiffness"``) -> path.
    default_inputs, default_outputs : bool
        The inputs/outputs are the defaults (`io_summary`).
    free_free : {"auto", "error"}
        The ``free_free`` option of the build.
    tol : float, optional
        The refinement tolerance asked for (default: the refinement's, else 0).
    out_of_core_mb : float, optional
        The in-core budget of an out-of-core factorization.
    times : dict, optional
        Stage times [s] (default: the build's own, ``info["times_s"]`` less the total).
    command : str
        The command recorded (``"reduce"``).

    Returns
    -------
    dict
        JSON-ready: ``command``, ``files``, ``retained``, ``default_inputs``,
        ``default_outputs``, ``partition``, ``budget``, ``xi``, ``solver``, ``free_free``,
        ``n_rigid_null``, ``n_dropped_rigid``, ``shift``, ``tol``, ``out_of_core_mb``,
        ``refine``, ``times_s``.
    """
    info = rom.info
    if isinstance(partition, Partition):
        if model is None:
            raise ValueError("provenance: describing a Partition needs the model")
        partition = partition_report(partition, model)
    if tol is None:
        tol = (info.get("refine") or {}).get("tol", 0.0)
    if times is None:
        times = {k: v for k, v in info.get("times_s", {}).items() if k != "total"}
    return {
        "command": command,
        "files": dict(files or {}),
        "retained": np.asarray(rom.retained).tolist(),
        "default_inputs": default_inputs,
        "default_outputs": default_outputs,
        "partition": partition,
        "budget": info.get("budget"),
        "xi": np.asarray(xi).tolist(),
        "solver": info.get("solver"),
        "free_free": free_free,
        "n_rigid_null": info.get("n_rigid_null", 0),
        "n_dropped_rigid": info.get("n_dropped_rigid", 0),
        "shift": info.get("shift", 0.0),
        "tol": tol,
        "out_of_core_mb": out_of_core_mb,
        "refine": info.get("refine"),
        "times_s": dict(times),
    }


def frequency_list(freq_hz: Sequence[float], n: int = 8) -> str:
    """The first ``n`` frequencies, 4 digits each, then ``...`` if there are more."""
    return ", ".join(f"{f:.4g}" for f in freq_hz[:n]) + (" ..." if len(freq_hz) > n else "")


def rom_summary(rom, *, times: Mapping[str, float] | None = None, memory: bool = True) -> str:
    """The report of a reduction: the ROM, its frequencies, certificates, times, memory.

    Parameters
    ----------
    rom : ReducedModel
        The result of `partcb.reduce`.
    times : dict, optional
        Stage times [s] to print (default: the build's, ``info["times_s"]``).
    memory : bool
        End with the peak memory of this process (`peak_rss_mb`).

    Returns
    -------
    str
        One line per item, in the order ``partcb reduce`` prints them.
    """
    from .certify import SturmResult
    from .linalg import is_rigid
    from .summaries import certificate_summary

    info = rom.info
    lines = []
    if info.get("n_rigid_null"):
        lines.append(
            f"free-free: K_oo is singular; mass-shifted factorization (alpha = "
            f"{-info['shift']:.3g}), {info['n_rigid_null']} rigid-body vectors added to T"
        )
    n_rig = int(np.sum(is_rigid(rom.omega2)))
    n_modal = info["budget"]["total"] - info.get("n_dropped_rigid", 0)
    if "keep" in info:
        n_modal = info["keep"]["n_certified"]
    lines.append(
        f"ROM: N_r = {rom.n_r} ({n_modal} modes"
        + (" certified" if "keep" in info else "")
        + f" + {rom.retained.size} retained"
        + (f" + {info['n_rigid_null']} rigid" if info.get("n_rigid_null") else "")
        + f"), {n_rig} rigid-body modes"
    )
    lines.append(f"lowest reduced frequencies [Hz]: {frequency_list(rom.freq_hz)}")
    sturm = info.get("certificate", {}).get("sturm")
    lines.append(certificate_summary(rom.error_bound, info.get("refine"), sturm))
    if sturm is not None:
        lines.append(SturmResult.from_dict(sturm).summary())
    ev = getattr(rom, "residuals", None)
    if ev is not None:
        spec = ev.spectrum
        proved = (
            f"{spec.upper.size} exact modes proved below {np.sqrt(spec.sigma) / (2 * np.pi):.4g} "
            "Hz by a Sturm count"
            if spec.sigma is not None
            else "no Sturm count passed, so the bound takes the global spectral factor"
        )
        lines.append(f"FRF evidence stored ({proved}): partcb check bounds |G - G_r| "
                     "with no solve")  # fmt: skip
    if times is None:
        times = {k: v for k, v in info.get("times_s", {}).items() if k != "total"}
    lines.append("timings [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in times.items()))
    fs = info.get("factor_stats_K_oo") or {}
    if fs.get("out_of_core"):
        lines.append(f"out-of-core: {fs['ooc_disk_mb']:.0f} MB of the K_oo factor on disk")
    if fs.get("ranks", 1) > 1:
        per = " / ".join(f"{v:.0f}" for v in fs["factor_mb_per_rank"])
        lines.append(
            f"K_oo factor per MPI rank [MB]: {per} ({info.get('solver')}, "
            f"{fs.get('ordering', '?')} ordering)"
        )
    if memory:
        lines.append(f"peak memory: {peak_rss_mb():.0f} MB (this process; workers apart)")
    return "\n".join(lines)
