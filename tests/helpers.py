"""Random test models (seeded)."""

import numpy as np
import scipy.sparse as sp

from partcb import StructuralModel


def random_model(n=40, seed=0, consistent_mass=False, bandwidth=3, n_in=2):
    """A random banded SPD stiffness with a lumped or consistent mass, B0 and S1."""
    rng = np.random.default_rng(seed)
    diags = []
    for k in range(1, bandwidth + 1):
        diags.append(-rng.uniform(0.2, 1.0, n - k))
    K = sp.diags(diags, list(range(1, bandwidth + 1)), shape=(n, n))
    K = K + K.T
    K = K + sp.diags(np.abs(K).sum(axis=1).A1 + rng.uniform(0.1, 1.0, n))
    if consistent_mass:
        off = rng.uniform(0.0, 0.2, n - 1)
        M = sp.diags([off, off], [1, -1], shape=(n, n)) + sp.diags(rng.uniform(1.0, 2.0, n))
    else:
        M = sp.diags(rng.uniform(0.5, 2.0, n))
    act = rng.choice(n, n_in, replace=False)
    B0 = sp.csr_matrix((np.ones(n_in), (act, np.arange(n_in))), shape=(n, n_in))
    S1 = sp.csr_matrix(B0.T)
    return StructuralModel(K=K.tocsr(), M=M.tocsr(), B0=B0, S1=S1, name=f"random{seed}")
