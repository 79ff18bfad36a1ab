"""Thread pools of the dense products: numpy's OpenBLAS on one thread around sparse solves.

partcb's dense work is tall and thin (N x a few hundred columns) and alternates with the
sparse solver's block solves. MKL (PARDISO) keeps its OpenMP threads spinning for a
while after each solve and OpenBLAS does the same after each product, so on a 2-core
machine two OpenBLAS threads contend with MKL's for the cores. One OpenBLAS thread
leaves MKL's alone; the products lose little.
"""

from __future__ import annotations

import functools

__all__ = ["dense_one_thread"]


def dense_one_thread():
    """A context with OpenBLAS (numpy's dense products) on one thread, MKL left alone.

    The refinement's and certificate's dense products are tall and thin (N x a few
    hundred); a second OpenBLAS thread gains little on an idle machine, and on a loaded
    one its spinning made a 1e4-DOF refined build 3.5x slower (8.1 s against 2.3 s with
    one thread, same run). MKL, which runs the PARDISO solves, keeps its threads.
    """
    return _openblas().limit(limits=1)


@functools.lru_cache(maxsize=1)
def _openblas():
    """The OpenBLAS thread pools, found once (inspecting the loaded libraries is slow)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController().select(internal_api="openblas")
