"""Evidence that a reduced model is faithful to the full one.

`check_rom` compares a second-order reduced model (a `partcb.rom.ReducedModel`, made by
`partcb.reduce` or read by `partcb.io.load_rom`) with the full model it came from:

- the lowest ``k`` natural frequencies, reduced vs full (the full ones by a sparse
  shift-invert eigen-solve, skipped above `FULL_EIG_MAX` DOF);
- the MAC of the full modes against the expanded reduced modes ``T Phi*`` (mass
  weighted), and a subspace MAC that is meaningful for repeated frequencies;
- Ritz residuals ``||K phi - omega^2 M phi|| / ||K phi||`` of the expanded modes
  (cheap: one product with K and M per mode; needs ``T``);
- the actuator -> sensor frequency response, full (sparse solves of
  ``K - omega^2 M``) vs reduced (the modal form of Eq. 18), sampled over a band.

Results are a frozen `CheckReport` with `CheckReport.to_markdown` and
`CheckReport.to_dict`; `partcb.frfplots.plot_check_frf` and `partcb.plots.plot_mac` draw
it, `partcb.report.write_check` writes all of it to a folder.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .frfbound import FRFBound
from .frfevidence import bound_evidence, bound_summary, frequency_grid, off_resonance
from .linalg import is_rigid, lowest_modes, mass_shift
from .model import ModelError, StructuralModel, collocated_outputs
from .response import ModalSystem, frf_full, frf_modal, mac
from .rom import ReducedModel
from .validate import integer, real

__all__ = [
    "FULL_EIG_MAX",
    "CLUSTER_RTOL",
    "CheckReport",
    "check_rom",
    "default_io",
]

#: Above this many DOF the full eigen-solve of the check is skipped (with a notice): a
#: shift-invert Lanczos solve of a few modes needs one sparse factorization of K, which
#: at 2e5 DOF of a 3-D structure takes minutes and gigabytes.
FULL_EIG_MAX = 200_000

#: Full modes whose eigenvalues lie within this relative distance form a cluster; the
#: subspace MAC of a reduced mode sums its MAC over the cluster (repeated or nearly
#: repeated frequencies make single-mode MAC arbitrary).
CLUSTER_RTOL = 1e-2


@dataclass(frozen=True, eq=False)
class CheckReport:
    """What `check_rom` found.

    Attributes
    ----------
    k : int
        Number of modes compared.
    n_full, n_r : int
        DOF of the full and the reduced model.
    freq_rom_hz : ndarray, shape (k,)
        Lowest reduced natural frequencies [Hz].
    freq_full_hz : ndarray, shape (k,) or None
        Lowest full natural frequencies [Hz] (None if the full solve was skipped).
    freq_rel_err : ndarray, shape (k,) or None
        ``(f_rom - f_full) / f_full``; NaN for rigid-body modes.
    rigid : ndarray of bool, shape (k,)
        Which of the lowest reduced modes are rigid-body (``omega^2 ~ 0``).
    mac : ndarray, shape (k, k) or None
        MAC of full mode i (rows) against expanded reduced mode j (columns).
    mac_diag : ndarray, shape (k,) or None
        ``mac[j, j]``.
    mac_subspace : ndarray, shape (k,) or None
        Sum of ``mac[i, j]`` over the full modes i in the frequency cluster of mode j
        (`CLUSTER_RTOL`; all rigid-body modes form one cluster): the squared cosine of
        the angle between the reduced mode and the full modes it should lie among.
    residuals : ndarray, shape (k,) or None
        ``||K phi - omega^2 M phi|| / ||K phi||`` of ``phi = T Phi*_j``; for rigid-body
        modes ``||K phi|| / (omega^2_max ||M phi||)`` instead.
    freq_hz : ndarray, shape (n_freq,)
        Frequencies of the FRF samples [Hz].
    H_full, H_rom : ndarray, shape (n_freq, q, p), complex, or None
        Undamped actuator -> sensor frequency responses.
    frf_rel_err : ndarray, shape (n_freq,) or None
        ``||H_rom - H_full||_F / ||H_full||_F`` at each sample.
    frf_low_hz : float or None
        Upper end of the "low-frequency" range: half the first elastic frequency.
    notices : tuple of str
        What was skipped and why.
    error_bound : ndarray, shape (k,) or None
        The ROM's certified relative eigenvalue error bounds (`partcb.certify`).
    sturm : dict or None
        A Sturm count (`partcb.certify.SturmResult.to_dict`) when asked for.
    frf_bound : FRFBound or None
        The certified bound of the damped FRF error of every pair (`partcb.frfbound`),
        at ``freq_hz`` plus the reduced resonances (None: not available, see notices).
    frf_bound_true : ndarray, shape (n_w, q, p) or None
        The true error at the same frequencies and damping, where the complete model was
        solved densely (up to `partcb.response.FULL_DENSE_MAX` DOF).
    frf_bound_ref_floor : ndarray, shape (n_w, q, p) or None
        The round-off of that dense reference (its modal sum): the true error is known
        only to that.
    """

    k: int
    n_full: int
    n_r: int
    freq_rom_hz: np.ndarray
    freq_full_hz: np.ndarray | None
    freq_rel_err: np.ndarray | None
    rigid: np.ndarray
    mac: np.ndarray | None
    mac_diag: np.ndarray | None
    mac_subspace: np.ndarray | None
    residuals: np.ndarray | None
    freq_hz: np.ndarray
    H_full: np.ndarray | None
    H_rom: np.ndarray | None
    frf_rel_err: np.ndarray | None
    frf_low_hz: float | None
    notices: tuple[str, ...] = ()
    error_bound: np.ndarray | None = None
    sturm: dict | None = None
    frf_bound: FRFBound | None = None
    frf_bound_true: np.ndarray | None = None
    frf_bound_ref_floor: np.ndarray | None = None

    @property
    def frf_err_low(self) -> float | None:
        """Largest FRF relative error below `frf_low_hz` (static-correction region)."""
        if self.frf_rel_err is None or self.frf_low_hz is None:
            return None
        sel = self.freq_hz <= self.frf_low_hz
        return float(self.frf_rel_err[sel].max()) if sel.any() else None

    @property
    def frf_err_median(self) -> float | None:
        """Median FRF relative error over the band."""
        return None if self.frf_rel_err is None else float(np.median(self.frf_rel_err))

    @property
    def frf_err_max(self) -> float | None:
        """Largest FRF relative error over the band (peaks near resonances)."""
        return None if self.frf_rel_err is None else float(self.frf_rel_err.max())

    def to_dict(self) -> dict:
        """JSON-serialisable summary (FRFs as relative errors, not complex arrays)."""

        def lst(a):
            return None if a is None else np.asarray(a).tolist()

        return {
            "k": self.k,
            "n_full": self.n_full,
            "n_r": self.n_r,
            "freq_rom_hz": lst(self.freq_rom_hz),
            "freq_full_hz": lst(self.freq_full_hz),
            "freq_rel_err": [None if not np.isfinite(e) else float(e) for e in self.freq_rel_err]
            if self.freq_rel_err is not None
            else None,
            "rigid": lst(self.rigid),
            "mac_diag": lst(self.mac_diag),
            "mac_subspace": lst(self.mac_subspace),
            "residuals": lst(self.residuals),
            "frf_hz": lst(self.freq_hz),
            "frf_rel_err": lst(self.frf_rel_err),
            "frf_low_hz": self.frf_low_hz,
            "frf_err_low": self.frf_err_low,
            "frf_err_median": self.frf_err_median,
            "frf_err_max": self.frf_err_max,
            "notices": list(self.notices),
            "error_bound": lst(self.error_bound),
            "sturm": self.sturm,
            "frf_bound": self._bound_dict(),
        }

    def _bound_dict(self) -> dict | None:
        if self.frf_bound is None:
            return None
        d = self.frf_bound.to_dict()
        t = self.frf_bound_true
        d["true_error"] = None if t is None else t.reshape(t.shape[0], -1).max(axis=1).tolist()
        return d

    def bound_summary(self) -> str | None:
        """One line on the certified FRF error bound (None if there is none)."""
        return bound_summary(self.frf_bound, self.frf_bound_true, self.frf_bound_ref_floor)

    def to_markdown(self) -> str:
        """The report as a markdown table plus a few summary lines."""
        out = [
            f"# ROM check: N = {self.n_full} -> N_r = {self.n_r}, lowest {self.k} modes",
            "",
        ]
        out += [f"> {n}" for n in self.notices]
        if self.notices:
            out.append("")
        head = (
            "| mode | f_full [Hz] | f_rom [Hz] | rel. error | MAC | subspace MAC | residual "
            "| certified bound (omega^2) |"
        )
        out += [head, "|---:|---:|---:|---:|---:|---:|---:|---:|"]

        def f(a, j, fmt):
            if a is None or not np.isfinite(a[j]):
                return "-"
            return format(a[j], fmt)

        for j in range(self.k):
            tag = " (rigid)" if self.rigid[j] else ""
            out.append(
                f"| {j + 1}{tag} | {f(self.freq_full_hz, j, '.6g')} | "
                f"{f(self.freq_rom_hz, j, '.6g')} | {f(self.freq_rel_err, j, '.2e')} | "
                f"{f(self.mac_diag, j, '.4f')} | {f(self.mac_subspace, j, '.4f')} | "
                f"{f(self.residuals, j, '.2e')} | {f(self.error_bound, j, '.1e')} |"
            )
        out.append("")
        if self.error_bound is not None:
            out.append(
                "certified bound: of the relative eigenvalue (omega^2) error, from the Ritz "
                "residuals; per mode index where a Sturm count shows no mode missing"
            )
        if self.sturm is not None:
            from .certify import SturmResult

            out.append(SturmResult.from_dict(self.sturm).summary())
        if self.frf_bound is not None:
            out.append(self.bound_summary())
        if self.frf_rel_err is not None:
            lo = self.frf_err_low
            out.append(
                f"FRF (undamped, {self.freq_hz.size} samples, {self.freq_hz[0]:.4g}-"
                f"{self.freq_hz[-1]:.4g} Hz): relative error median {self.frf_err_median:.2e}, "
                f"max {self.frf_err_max:.2e}"
                + (f", below {self.frf_low_hz:.4g} Hz max {lo:.2e}" if lo is not None else "")
            )
        return "\n".join(out) + "\n"


def default_io(model: StructuralModel, retained: np.ndarray) -> StructuralModel:
    """Give a model without actuators or sensors unit ones at the retained DOF.

    Where ``B0`` is missing it becomes ``[e_s1, e_s2, ...]`` (unit forces at the
    retained DOF); where ``S1`` and ``S2`` are missing, ``S1 = B0'`` (given or default
    B0: `partcb.model.collocated_outputs`, the one rule of the default outputs), so
    output i is the displacement at input i. So a model given as a bare K, M pair still
    has a non-empty input-output map for the state-space of Eq. (18).

    Parameters
    ----------
    model : StructuralModel
    retained : ndarray of int
        Retained DOF.

    Returns
    -------
    StructuralModel
    """
    retained = np.asarray(retained, dtype=np.int64)
    n, r = model.n_dof, retained.size
    changes = {}
    if model.B0 is None and r:
        changes["B0"] = sp.csr_matrix((np.ones(r), (retained, np.arange(r))), shape=(n, r))
    return collocated_outputs(model.with_(**changes) if changes else model)


def check_rom(
    model: StructuralModel,
    rom,
    *,
    k: int = 10,
    n_freq: int = 200,
    band_hz: tuple[float, float] | None = None,
    full: bool = True,
    solver: str = "auto",
    progress: Callable | None = None,
    sturm: bool = False,
    xi: float | None = None,
    bound: bool = True,
) -> CheckReport:
    """Compare a reduced model with the full model it was made from.

    Parameters
    ----------
    model : StructuralModel
        The full model (with the B0/S1/S2 the ROM was made with; a bare K, M model
        gets unit inputs/outputs at the ROM's retained DOF, see `default_io`).
    rom : ReducedModel
        The reduced model. MAC and residuals need its basis ``T``.
    k : int
        Number of lowest modes to compare.
    n_freq : int
        FRF samples.
    band_hz : (float, float), optional
        FRF band [Hz]; default 0 to 1.5 x the k-th reduced frequency (from a small
        positive frequency if there are rigid-body modes).
    full : bool
        Solve the full eigenproblem (skipped anyway above `FULL_EIG_MAX` DOF) and the
        full FRF (the certified FRF bound needs neither).
    solver : str
        Factorization back end of the full eigen-solve.
    sturm : bool
        Also run a Sturm count (`partcb.certify.sturm_rom`) just above the k-th
        reduced eigenvalue: proves that no exact mode below it is missing.
    progress : callable, optional
        ``tqdm``-like wrapper of the FRF frequency loop.
    xi : float, optional
        Modal damping ratio of the certified FRF bound (default: the ROM's ``xi`` if
        positive, else `partcb.methods.modal.DEFAULT_XI`).
    bound : bool
        Compute the certified FRF error bound (`partcb.frfbound`; needs ``T``, any size).

    Returns
    -------
    CheckReport

    Notes
    -----
    Both sampled FRFs are undamped (``C`` and ``xi`` ignored): the comparison measures the
    basis alone; samples are log-spaced with a ladder at every reduced resonance
    (`partcb.frfevidence.frequency_grid`), moved 0.5 % off the resonances of both models.
    The certified bound is of the damped FRF (Rayleigh C plus ``xi``), at the same
    samples plus the reduced resonances. The low-frequency error (below half the first
    elastic frequency) is where a missing static correction or a wrong ``T'B0`` shows.
    """
    n_freq = integer(n_freq, "n_freq (FRF samples)", minimum=1)
    k = integer(k, "k (modes compared)", minimum=1)
    if xi is not None:
        xi = real(xi, "xi (the FRF bound's modal damping)", lo=0.0, hi=1.0, hi_open=True)
    if band_hz is not None:
        lo, hi = (real(f, "the FRF band [Hz]", lo=0.0) for f in band_hz)
        if not hi > lo:
            raise ModelError(f"the FRF band must run from low to high, got {band_hz}")
        band_hz = (lo, hi)
    if not isinstance(rom, ReducedModel):
        raise ModelError(
            f"check needs a second-order ROM (mode shapes, T); a {rom.method} ROM is first order"
        )
    omega2, Phi, T, B_red, S1_red, S2_red = (
        rom.omega2,
        rom.Phi,
        rom.T,
        rom.B_red,
        rom.S1_red,
        rom.S2_red,
    )
    retained = np.asarray(rom.retained, dtype=np.int64)
    n_r = omega2.size
    n_full = rom.n_full
    if n_full != model.n_dof or (T is not None and T.shape[0] != model.n_dof):
        raise ModelError(
            f"the ROM was made from a model with {n_full} DOF, this model has {model.n_dof}"
        )
    k = int(min(k, n_r))
    notices: list[str] = []
    w2max = float(np.max(np.abs(omega2))) if n_r else 1.0
    rigid = is_rigid(omega2[:k], w2max)
    f_rom = np.sqrt(np.clip(omega2, 0, None)) / (2 * np.pi)

    # full modes
    w_full = Phi_full = None
    if full and model.n_dof > FULL_EIG_MAX:
        notices.append(
            f"full eigen-solve skipped: {model.n_dof} DOF > {FULL_EIG_MAX} (FULL_EIG_MAX)"
        )
    elif full and k:
        # rigid modes in the ROM: K is singular, shift at once (a factor of singular K
        # may swallow the zero pivot and not fail); else the mass-shift retry if it is
        shift = -mass_shift(model.K, model.M) if rigid.any() else "auto"
        w_full, Phi_full = lowest_modes(model.K, model.M, k, solver=solver, shift=shift)
    elif not full:
        notices.append("full eigen-solve not asked for (full=False)")

    f_full = rel = None
    if w_full is not None:
        f_full = np.sqrt(np.clip(w_full, 0, None)) / (2 * np.pi)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(
                rigid | is_rigid(w_full, w2max),
                np.nan,
                (f_rom[:k] - f_full) / f_full,
            )

    # MAC and residuals need the expanded modes
    M_ = mac_diag = mac_sub = resid = None
    if T is None:
        notices.append(
            "the ROM has no basis T (write it with partcb reduce --save-T, or save_rom(..., "
            "include_T=True)): MAC and Ritz residuals skipped"
        )
    elif k:
        X = np.asarray(T) @ Phi[:, :k]
        KX, MX = model.K @ X, model.M @ X
        r = np.linalg.norm(KX - MX * omega2[:k], axis=0)
        nk = np.linalg.norm(KX, axis=0)
        nm = np.linalg.norm(MX, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            resid = np.where(rigid, nk / (w2max * nm), r / nk)
        if Phi_full is not None:
            M_ = mac(Phi_full, X, model.M)
            mac_diag = np.diag(M_).copy()
            wf = w_full
            rigid_f = is_rigid(wf, w2max)
            mac_sub = np.empty(k)
            for j in range(k):
                if rigid_f[j]:
                    members = rigid_f
                else:
                    members = ~rigid_f & (np.abs(wf - wf[j]) <= CLUSTER_RTOL * abs(wf[j]))
                mac_sub[j] = M_[members, j].sum()

    # FRF
    io_model = default_io(model, retained)
    freq_hz = np.zeros(0)
    H_f = H_r = frf_err = None
    low_hz = None
    if B_red is None or S1_red is None or io_model.B0 is None or io_model.S1 is None:
        notices.append("FRF skipped: the ROM or the model has no inputs/outputs")
    elif B_red.shape[1] != io_model.n_inputs or S1_red.shape[0] != io_model.n_outputs:
        notices.append(
            f"FRF skipped: the ROM has {B_red.shape[1]} inputs and {S1_red.shape[0]} outputs, "
            f"the model {io_model.n_inputs} and {io_model.n_outputs}"
        )
    elif n_r:
        elastic = f_rom[~is_rigid(omega2, w2max)]
        if band_hz is None:
            top = f_rom[k - 1] if k and f_rom[k - 1] > 0 else f_rom.max(initial=0.0)
            hi = 1.5 * top if top > 0 else 1.0
            lo = hi / n_freq if rigid.any() or is_rigid(omega2, w2max).any() else 0.0
        else:
            lo, hi = (float(b) for b in band_hz)
            if not (0 <= lo < hi):
                raise ModelError(f"the FRF band must satisfy 0 <= low < high, got {band_hz}")
        res = [f_rom] + ([f_full] if f_full is not None else [])
        freq_hz = np.unique(
            off_resonance(frequency_grid(lo, hi, int(n_freq), f_rom), np.concatenate(res))
        )
        # samples moved onto one another: one of them is enough
        freq_hz = freq_hz[np.r_[True, np.diff(freq_hz) > 1e-9 * freq_hz[1:]]]
        first = elastic if f_full is None else f_full[~is_rigid(w_full, w2max)]
        low_hz = 0.5 * float(first[0]) if first.size else None
        omega = 2 * np.pi * freq_hz
        undamped = dataclasses.replace(io_model, C=None)
        sys = ModalSystem(omega2, Phi.T @ B_red, S1_red @ Phi, S2_red @ Phi)
        H_r = frf_modal(sys, omega, 0.0)
        if full:
            H_f = frf_full(undamped, omega, solver=solver, progress=progress)
            num = np.linalg.norm((H_r - H_f).reshape(len(omega), -1), axis=1)
            den = np.linalg.norm(H_f.reshape(len(omega), -1), axis=1)
            frf_err = num / np.where(den > 0, den, 1.0)

    fb = fb_true = ref_floor = None
    if bound and freq_hz.size and T is None and getattr(rom, "residuals", None) is None:
        notices.append(
            "no certified FRF bound: the ROM has no basis T and no FRF evidence (write it "
            "with partcb reduce --evidence or --save-T)"
        )
    elif bound and freq_hz.size:
        fb, fb_true, ref_floor, more = bound_evidence(
            io_model, rom, freq_hz, f_rom, xi=xi, dense=full, solver=solver
        )
        notices += more
    if freq_hz.size and not full:
        evidence = "the certified bound is the evidence" if fb is not None else "no FRF evidence"
        notices.append(f"full FRF solves skipped (full=False): {evidence}")
    bound = getattr(rom, "error_bound", None)
    sturm_res = None
    if sturm:
        from .certify import sturm_rom

        sturm_res = sturm_rom(model, rom, k, solver=solver).to_dict()
    return CheckReport(
        error_bound=None if bound is None else np.asarray(bound)[:k],
        sturm=sturm_res,
        k=k,
        n_full=model.n_dof,
        n_r=n_r,
        freq_rom_hz=f_rom[:k],
        freq_full_hz=f_full,
        freq_rel_err=rel,
        rigid=rigid,
        mac=M_,
        mac_diag=mac_diag,
        mac_subspace=mac_sub,
        residuals=resid,
        freq_hz=freq_hz,
        H_full=H_f,
        H_rom=H_r,
        frf_rel_err=frf_err,
        frf_low_hz=low_hz,
        notices=tuple(notices),
        frf_bound=fb,
        frf_bound_true=fb_true,
        frf_bound_ref_floor=ref_floor,
    )
