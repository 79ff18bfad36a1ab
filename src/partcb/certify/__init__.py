"""Certified eigenvalue errors of a reduced model, and the Sturm count that proves the index.

A reduced model is a Rayleigh-Ritz approximation of the pencil ``(K, M)``: its eigenvalues
``theta_j`` are upper bounds of the exact ``lambda_j`` (Courant-Fischer). What is left to
bound is ``theta_j - lambda_j``. It is bounded from the Ritz residuals in the *inverted*
pencil ``M x = mu K x`` (``mu = 1/lambda``), whose natural norm is the ``K^-1`` norm. That
norm needs no factorization of K: with ``Psi_o = -K_oo^-1 K_os`` (the constraint columns of
the partitioned basis) and the Guyan stiffness ``S = K_ss + K_so Psi_o``::

    K^-1 y = [K_oo^-1 y_o + Psi_o a_s; a_s],    S a_s = y_s + Psi_o' y_o

so the factor of ``K_oo`` that built the basis is all that is needed. It also holds for a
singular M (massless DOF). For a free-free structure (singular K) the same is done for the
shifted pencil ``K + alpha M`` with the shifted factor the build already holds.

The bounds (see ``docs/theory.md``, "Refinement and certificates"):

- residual bound: with ``y = x / ||x||_K`` and ``s = M y - mu K y``, an exact ``mu_i`` lies
  within ``eps = ||s||_{K^-1}`` of ``mu``;
- clusters: Ritz values whose intervals overlap are bounded together by the spectral norm
  of their residual block (Kahan), so close or repeated frequencies get one honest bound;
- quadratic (Kato-Temple) sharpening ``eps^2 / gap``, with the gap to the neighbouring
  intervals: valid when every interval holds exactly the eigenvalue of its own index,
  which is what the Sturm count (`sturm_check`) proves;
- the bound on ``mu`` becomes one on ``lambda``: ``lambda_j >= 1 / (mu_j + e)``, and the
  stored figure is relative, ``(theta_j - lambda_j) / lambda_j``.

The Sturm count is Sylvester's law of inertia: the number of negative pivots of an
``LDL'`` factorization of ``K - sigma M`` is the number of eigenvalues below ``sigma``.
"""

from ..errors import CertificateError
from ..summaries import certificate_summary
from .bounds import CHUNK, RitzResiduals, ritz_bounds, ritz_residuals
from .interior import SOLVE_CHUNK, Interior
from .sturm import SIGMA_MAX_REL, SturmResult, cluster_end, sturm_check, sturm_rom, sturm_shift

__all__ = [
    "Interior",
    "CertificateError",
    "ritz_bounds",
    "ritz_residuals",
    "RitzResiduals",
    "SturmResult",
    "cluster_end",
    "sturm_check",
    "sturm_rom",
    "sturm_shift",
    "certificate_summary",
    "SIGMA_MAX_REL",
    "CHUNK",
    "SOLVE_CHUNK",
]
