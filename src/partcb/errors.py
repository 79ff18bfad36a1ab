"""Every exception partcb raises on purpose, and `require` for optional extras.

The CLI turns any `PartcbError` into one line and exit status 2, so everything a user
can fix (a bad file, a bad option, a missing optional package) derives from it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = [
    "PartcbError",
    "ModelError",
    "ModelFileError",
    "MissingExtraError",
    "SingularMatrixError",
    "IndefiniteError",
    "FreeFreeError",
    "ExecutorError",
    "EXTRAS",
    "require",
]


class PartcbError(Exception):
    """Base class of all errors partcb raises on purpose."""


class ModelError(PartcbError, ValueError):
    """A model matrix, label or option is invalid."""


class ModelFileError(PartcbError, ValueError):
    """A model or ROM file is missing, malformed, truncated or does not hold what is needed."""


class MissingExtraError(PartcbError, ImportError):
    """An optional dependency is not installed; the message names the pip extra."""


class SingularMatrixError(PartcbError, ArithmeticError):
    """A matrix that must be positive definite is singular or indefinite."""


class IndefiniteError(SingularMatrixError):
    """K has a negative eigenvalue (not merely singular): no shift or method can help."""


class FreeFreeError(PartcbError, ValueError):
    """``K_oo`` is singular: the retained DOF do not restrain all rigid-body motion."""


class CertificateError(PartcbError, ValueError):
    """A certificate or Sturm count cannot be computed for this reduced model."""


class ExecutorError(PartcbError, RuntimeError):
    """A parallel executor could not be started or reached."""


#: Optional top-level packages and the pip extra of partcb that brings each.
EXTRAS = {
    "control": "control",
    "slycot": "control",
    "pymetis": "metis",
    "h5py": "hdf5",
    "pyyeti": "nastran",
    "ansys": "ansys",
    "pypardiso": "fast",
    "sksparse": "cholmod",
    "dask": "dask",
    "distributed": "dask",
    "matplotlib": "all",
}


def require(module: str, extra: str | None = None, what: str = "this") -> ModuleType:
    """Import an optional dependency, or raise one `MissingExtraError` with the pip hint.

    Parameters
    ----------
    module : str
        Module to import (e.g. ``"control"``, ``"ansys.mapdl.reader"``).
    extra : str, optional
        The partcb extra that installs it (default: looked up in `EXTRAS`).
    what : str
        What needs it, for the message (``"MATLAB v7.3 (HDF5) files"``).

    Returns
    -------
    module
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        extra = extra or EXTRAS.get(top, "all")
        raise MissingExtraError(
            f"{what} needs the optional package {top}: pip install 'partcb[{extra}]'"
        ) from exc
