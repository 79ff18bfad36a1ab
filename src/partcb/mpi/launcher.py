"""Which MPI launcher started this process, read without importing MPI, and ``COMM_WORLD``.

``mpi4py`` is imported only on the distributed path: `launcher_size` reads the
launcher's environment variables, so a plain single-process run of partcb never
initialises MPI.
"""

from __future__ import annotations

import os

from ..errors import MissingExtraError

__all__ = ["launcher_size", "launcher_rank", "world"]

_LAUNCHER_VARS = (
    ("OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"),  # Open MPI's mpirun
    ("PMIX_RANK", "PMIX_SIZE"),  # PMIx (srun --mpi=pmix)
    ("PMI_RANK", "PMI_SIZE"),  # MPICH / Intel MPI (Hydra), srun --mpi=pmi2
    # srun sets these for its job step; not SLURM_NTASKS, which an sbatch script has too
    ("SLURM_PROCID", "SLURM_STEP_NUM_TASKS"),
)


def _launcher_value(which: int) -> int | None:
    for names in _LAUNCHER_VARS:
        v = os.environ.get(names[which])
        if v is not None and v.strip().isdigit():
            return int(v)
    return None


def launcher_size() -> int:
    """Number of ranks the MPI launcher started (1 without one), read without importing MPI.

    Returns
    -------
    int
    """
    return _launcher_value(1) or 1


def launcher_rank() -> int:
    """The rank the launcher gave this process (0 without one), without importing MPI.

    Returns
    -------
    int
    """
    return _launcher_value(0) or 0


def world():
    """``MPI.COMM_WORLD`` (initialises MPI on first call).

    Raises
    ------
    MissingExtraError
        If ``mpi4py`` is not installed.
    """
    try:
        from mpi4py import MPI
    except ImportError as exc:
        raise MissingExtraError(
            "the MPI back end needs mpi4py and pymumps: apt-get install libmumps-dev "
            "openmpi-bin; pip install 'partcb[mpi]'"
        ) from exc
    return MPI.COMM_WORLD
