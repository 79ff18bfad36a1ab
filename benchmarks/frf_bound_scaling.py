"""Cost of the certified FRF bound against the ROM build on the lattices of scaling.py.

Builds the lattice of ``benchmarks/scaling.py`` (default ~1e5 DOF, N_r ~ 100), the ROM
(``partcb.reduce``, T kept), then the certified FRF bound over 1000 frequencies up to
1.2 x the 10th reduced frequency (modal damping 0.02), and prints both times, the
bound's stages (the one block solve and the Sturm count, then the per-frequency work)
and the ratio. Finally ``check_rom(..., full=False)`` writes check.json and the figures
with no full FRF solve. Times are wall-clock on whatever else runs on the machine.

With ``--default-path K`` the ROM is the default path's (`partcb reduce --target-modes K`,
one subdomain) built with ``evidence=True``: the residual data come from the build's
``K_oo`` factor, and the bound's cost is the build's ``evidence`` stage (its block solve
and Sturm count) plus the frequencies; with ``--sturm`` the build makes the Sturm count
(``partcb reduce --sturm``) and the evidence reuses it.

    PYTHONPATH=src python benchmarks/frf_bound_scaling.py --size 1e5 --out /tmp/chk1e5
    PYTHONPATH=src python benchmarks/frf_bound_scaling.py --size 1e5 --default-path 20
    PYTHONPATH=src python benchmarks/frf_bound_scaling.py --size 1e5 --default-path 20 --sturm
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from scaling import (
    N_MODES_TOTAL,
    _warm,
    build_case,
    default_subdomains,
    make_partition,
    spread_modes,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=float, default=1e5)
    ap.add_argument("--n-freq", type=int, default=1000)
    ap.add_argument("--tol", type=float, default=0.0, help="refinement (0: the paper's basis)")
    ap.add_argument("--out", help="also run check_rom(full=False) and write its files here")
    ap.add_argument("--default-path", type=int, metavar="K", help="the default path, K targets")
    ap.add_argument("--sturm", action="store_true", help="with --default-path: a build --sturm")
    args = ap.parse_args()
    if args.default_path:
        return default_path(args)

    from partcb.check import check_rom
    from partcb.frfbound import _galerkin_bound, residual_data
    from partcb.methods import reduce
    from partcb.report import write_check

    model, shape = build_case(args.size)
    part = make_partition(model, default_subdomains(model.n_dof))
    n_modes = spread_modes(N_MODES_TOTAL, part.n_subdomains)
    t0 = time.perf_counter()
    rom = reduce(model, partition=part, n_modes=n_modes, tol=args.tol)
    t_build = time.perf_counter() - t0
    wmax = 1.2 * np.sqrt(rom.omega2[9])
    omega = np.linspace(0, wmax, args.n_freq)
    t0 = time.perf_counter()
    d = residual_data(model, rom, xi=0.02)
    t_solve = time.perf_counter() - t0
    t0 = time.perf_counter()
    bound, _, G_r, _ = _galerkin_bound(d, omega)
    t_freq = time.perf_counter() - t0
    t_bound = t_solve + t_freq
    print(f"uptime: {os.getloadavg()} (load average; the machine is shared)")
    print(
        f"model: lattice {shape}, N = {model.n_dof}, N_r = {rom.n_r}, "
        f"{part.n_subdomains} subdomains"
    )
    print(f"ROM build (partcb.reduce):             {t_build:8.2f} s")
    print(f"FRF bound, block solve + Sturm count:  {t_solve:8.2f} s")
    print(f"FRF bound, {omega.size} frequencies:          {t_freq:8.2f} s")
    print(f"FRF bound total / ROM build:           {t_bound / t_build:8.1%}")
    print(f"Sturm count: {d.sturm}")
    rel = bound.reshape(omega.size, -1).max(1) / np.abs(G_r).reshape(omega.size, -1).max(1)
    print(f"bound / max|G_r|: median {np.median(rel):.2e}, max {rel.max():.2e}")
    if args.out:
        t0 = time.perf_counter()
        rep = check_rom(model, rom, full=False, xi=0.02)
        files = write_check(rep, args.out)
        print(
            f"check_rom(full=False) + files: {time.perf_counter() - t0:.1f} s -> "
            + ", ".join(str(f) for f in files)
        )
        print(rep.bound_summary())


def default_path(args) -> None:
    """The default path's ROM with its evidence computed in the build (``evidence=True``)."""
    from partcb.frfbound import Spectrum, _galerkin_bound
    from partcb.methods import reduce
    from partcb.methods.plan import choose_defaults
    from partcb.model import retained_dofs
    from partcb.partition import metis_partition

    _warm("auto")  # MKL loaded before the clock starts, as benchmarks/rival.py
    model, shape = build_case(args.size)
    retained = retained_dofs(model)
    t0 = time.perf_counter()
    plan = choose_defaults(model, retained, n_target=args.default_path, tol=1e-6)
    rom = reduce(model, partition=metis_partition(model, 1), retained=retained, tol=1e-6,
                 keep_T=False, evidence=True, sturm=args.sturm,
                 **plan.reduce_options())  # fmt: skip
    t_all = time.perf_counter() - t0
    t_ev = rom.info["times_s"]["evidence"]
    omega = np.linspace(0, 1.2 * np.sqrt(rom.omega2[9]), args.n_freq)
    t0 = time.perf_counter()
    bound, _, G_r, _ = _galerkin_bound(dataclasses.replace(rom.residuals, xi=0.02), omega)
    t_freq = time.perf_counter() - t0
    d = rom.residuals
    print(f"uptime: {os.getloadavg()} (load average)")
    where = ", Sturm count in the build" if args.sturm else ""
    print(f"model: lattice {shape}, N = {model.n_dof}, N_r = {rom.n_r}, default path, "
          f"{args.default_path} targets{where}")  # fmt: skip
    print(f"ROM build without the evidence:        {t_all - t_ev:8.2f} s")
    print(f"evidence (block solve + Sturm count):  {t_ev:8.2f} s")
    print(f"FRF bound, {omega.size} frequencies:          {t_freq:8.2f} s")
    print(f"FRF bound total / ROM build:           {(t_ev + t_freq) / (t_all - t_ev):8.1%}")
    print(f"Sturm count: {d.sturm}")
    g_max = np.abs(G_r).reshape(omega.size, -1).max(1)
    rel = bound.reshape(omega.size, -1).max(1) / g_max
    print(f"bound / max|G_r|: median {np.median(rel):.2e}, max {rel.max():.2e}")
    # the same data with nothing proved of the spectrum: the global factor 1 / (2 xi)
    none = dataclasses.replace(d, xi=0.02, sturm=None,
                               spectrum=Spectrum(np.zeros(0), np.zeros(0), None, 0.0))  # fmt: skip
    rel0 = _galerkin_bound(none, omega)[0].reshape(omega.size, -1).max(1) / g_max
    print(f"without a Sturm count: median {np.median(rel0):.2e}, max {rel0.max():.2e}")


if __name__ == "__main__":
    main()
