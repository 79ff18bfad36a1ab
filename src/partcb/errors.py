"""Every exception partcb raises on purpose, and `require` for optional extras.

The CLI turns any `PartcbError` into one line and exit status 2, so everything a user
can fix (a bad file, a bad option, a missing optional package) derives from it.

An error or warning about an option names it by a field in its message, ``{tol}``
(the option) or ``{free_free='auto'}`` (the option set to a value), always written with
`option`. ``str(error)`` spells the fields as Python (``tol``, ``free_free='auto'``);
`PartcbError.render` spells them as a caller's interface does (the CLI: ``--tol``,
``--free-free``), so the same error reads right from Python and from the command line
without rewriting its text. ``error.param`` is the option the error concerns.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from types import ModuleType

__all__ = [
    "option",
    "render",
    "python_spelling",
    "Spelling",
    "PartcbError",
    "PartcbWarning",
    "ModelError",
    "ModelFileError",
    "MissingExtraError",
    "SingularMatrixError",
    "IndefiniteError",
    "FreeFreeError",
    "OutOfMemoryError",
    "ExecutorError",
    "EXTRAS",
    "require",
]


#: ``spell(name, value)`` -> how an interface writes option ``name`` (``value`` None) or
#: ``name`` set to ``value`` (its Python literal, e.g. ``"'auto'"``); None: as Python.
Spelling = Callable[[str, "str | None"], "str | None"]

# {name}, {name=value} or {name|python}: an option field of a message (`option`)
_FIELD = re.compile(r"\{([A-Za-z_]\w*)(?:=([^{}|]*))?(?:\|([^{}]*))?\}")


def option(
    name: str, value: object = None, *, metavar: str | None = None, python: str | None = None
) -> str:
    """The message field of option ``name`` (set to ``value`` if given).

    ``metavar`` stands for a value to be given (``n_target=N``, ``--target-modes N``).
    ``python`` is what Python readers are told instead of the name (a function that
    takes the option's place there, ``load_model`` for the CLI's ``--model``).

    Examples
    --------
    >>> option("tol"), option("free_free", "auto"), option("model", python="load_model")
    ('{tol}', "{free_free='auto'}", '{model|load_model}')
    >>> render(f"say how many: {option('n_target', metavar='N')}")
    'say how many: n_target=N'
    >>> render(f"raise {option('symmetry_rtol')}")
    'raise symmetry_rtol'
    """
    if not name.isidentifier():
        raise ValueError(f"an option field names a parameter, got {name!r}")
    text = name if value is None else f"{name}={value!r}"
    if metavar is not None:
        text = f"{name}={metavar}"
    if python is not None:
        text += f"|{python}"
    return "{" + text + "}"


def python_spelling(name: str, value: str | None, python: str | None = None) -> str:
    """The Python spelling of an option field: ``tol``, ``free_free='auto'``."""
    if python is not None:
        return python
    return name if value is None else f"{name}={value}"


def render(template: str, spell: Spelling | None = None) -> str:
    """``template`` with its option fields spelled by ``spell`` (default: as Python).

    ``spell(name, value)`` returns None for an option its interface does not have: that
    field keeps its Python spelling.
    """

    def field(m: re.Match) -> str:
        text = spell(m[1], m[2]) if spell is not None else None
        return python_spelling(m[1], m[2], m[3]) if text is None else text

    return _FIELD.sub(field, template)


class _Phrased:
    """A message whose option fields (`option`) are spelled when it is shown."""

    def __init__(self, message: object = "", *args, param: str | None = None) -> None:
        self.template = str(message)
        #: The Python name of the option the message concerns (None: no option).
        self.param = param
        super().__init__(render(self.template), *args)

    def render(self, spell: Spelling | None = None) -> str:
        """The message with its options spelled by ``spell`` (default: as Python)."""
        return render(self.template, spell)

    def within(self, context: str):
        """The same error (type, option, fields), its message after ``context: ``."""
        return type(self)(f"{context}: {self.template}", *self.args[1:], param=self.param)

    def __reduce__(self):
        # pickled from a worker process: the fields and the option survive
        return (_rebuild, (type(self), self.template, self.args[1:], self.param))


def _rebuild(cls: type, template: str, args: tuple, param: str | None):
    return cls(template, *args, param=param)


class PartcbError(_Phrased, Exception):
    """Base class of all errors partcb raises on purpose.

    Parameters
    ----------
    message : str
        The message; options in it are fields written with `option`.
    param : str, optional
        The Python name of the option the error concerns (``error.param``).
    """


class PartcbWarning(_Phrased, RuntimeWarning):
    """A warning whose message may name options (fields written with `option`)."""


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


class OutOfMemoryError(PartcbError, MemoryError):
    """A factorization needs more memory than the machine gives (refused, or it ran out)."""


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
