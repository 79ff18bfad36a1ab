"""``partcb.validate``: the Python API refuses what the readers and the CLI refuse."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from helpers import random_model

from partcb import StructuralModel, reduce
from partcb.compare import CompareSettings, check_sizes
from partcb.errors import ModelError
from partcb.lqg import LQGWeights
from partcb.partition import Partition

N = 20
PART = Partition.from_sets([np.arange(10), np.arange(10, N)], N)


@pytest.fixture(scope="module")
def model():
    return random_model(N, seed=4)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"K": "abc"}, "must hold real numbers"),
        ({"K": [[1, 2], [3]]}, "not a matrix of numbers"),
        ({"M": sp.csr_matrix((N, N))}, "no mass at all"),
        ({"symmetry_rtol": -1}, "symmetry_rtol must lie in"),
        ({"symmetry_rtol": "1e-6"}, "symmetry_rtol must be a number"),
        ({"name": 3}, "name must be a string"),
    ],
)
def test_model_refuses_bad_matrices(model, change, match):
    with pytest.raises(ModelError, match=match):
        model.with_(**change)


def test_complex_and_bool_matrices_refused(model):
    with pytest.raises(ModelError, match="complex"):
        model.with_(K=model.K.astype(complex) * (1 + 1j))
    with pytest.raises(ModelError, match="complex"):  # even with a zero imaginary part
        StructuralModel(K=model.K.toarray().astype(complex), M=model.M)
    with pytest.raises(ModelError, match="dtype bool"):
        model.with_(K=model.K.astype(bool))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"retained": [1.5]}, "not an integer"),
        ({"retained": ["28:UX"]}, "DOF label '28:UX': this model has no node labels"),
        ({"retained": [True]}, "index or a node:direction"),
        ({"retained": [N]}, "out of range"),
        ({"n_modes": [2.5, 3]}, r"n_modes\[0\] must be an integer"),
        ({"n_modes": ["10", 3]}, r"n_modes\[0\] must be an integer"),
        ({"n_modes": -1}, "at least 0"),
        ({"n_modes": "10"}, "an int or a sequence"),
        ({"free_free": "maybe"}, "free_free must be one of"),
        ({"solver": "fast"}, "solver must be one of"),
        ({"partition": [0, 1]}, "partition must be a Partition"),
    ],
)
def test_reduce_refuses_bad_options(model, kwargs, match):
    kwargs = {"partition": PART, "n_modes": [3, 3], **kwargs}
    with pytest.raises(ModelError, match=match):
        reduce(model, **kwargs)


def test_integral_numbers_are_accepted(model):
    a = reduce(model, partition=PART, n_modes=[3, 3], retained=[2, 15])
    b = reduce(model, partition=PART, n_modes=np.array([3, 3]), retained=np.array([2.0, 15.0]))
    assert np.array_equal(a.K_red, b.K_red)


@pytest.mark.parametrize(
    "xi, match",
    [(-1, r"\[0, 1\)"), (float("nan"), "finite"), (1.0, r"\[0, 1\)"), ("a", "real number"),
     ([0.1, 0.2], "2 damping ratios, but there are"), (np.full(8, np.nan), "finite")],
)  # fmt: skip
def test_state_space_refuses_bad_damping(model, xi, match):
    rom = reduce(model, partition=PART, n_modes=[3, 3])
    with pytest.raises(ModelError, match=match):
        rom.state_space(xi)
    A, *_ = rom.state_space(np.full(rom.n_r, 0.02))  # one ratio per mode is fine
    assert A.shape == (2 * rom.n_r, 2 * rom.n_r)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"t_final": 0.0}, "t_final"),
        ({"t_final": -1.0}, "t_final"),
        ({"t_final": float("nan")}, "t_final"),
        ({"k_eig": 0}, "k_eig"),
        ({"xi": 0.0}, "xi > 0"),
        ({"weights": LQGWeights(q_y=1.0, r_u=1.0)}, None),
    ],
)
def test_compare_settings_are_checked(kwargs, match):
    if match is None:
        CompareSettings(**kwargs)
        return
    with pytest.raises(ModelError, match=match):
        CompareSettings(**kwargs)


def test_bad_compare_sizes_and_lqg_weights_are_refused():
    with pytest.raises(ModelError, match="q_y"):
        LQGWeights(q_y=-10)
    for bad in ([0], [-4], [500], [], "4"):
        with pytest.raises(ModelError):
            check_sizes(bad, 84)
    assert check_sizes([4, 10.0], 84) == [4, 10]


def test_memory_refusal_names_out_of_core_as_each_interface_does():
    from partcb.cli import build_parser
    from partcb.cli.common import cli_message
    from partcb.errors import OutOfMemoryError
    from partcb.mpi.memory import check_memory

    reps = [{"host": "n1", "est_incore_mb": 900.0, "est_ooc_mb": 90.0, "mem_available_mb": 100.0}]
    with pytest.raises(OutOfMemoryError) as info:
        check_memory(reps, out_of_core=False, mem_relax=0)
    err = info.value
    assert isinstance(err, MemoryError) and err.param == "out_of_core"
    assert "use partcb.linalg.out_of_core(MB) (MUMPS then needs about 90 MB" in str(err)
    args = build_parser().parse_args(["reduce", "--out", "rom.npz"])  # its flags: args._flags
    cli = cli_message(err, args._flags)
    assert "use --out-of-core MB (MUMPS then needs about 90 MB per rank)" in cli
    with pytest.raises(OutOfMemoryError, match="out of core needs about 90 MB") as info:
        check_memory([{**reps[0], "mem_available_mb": 50.0}], out_of_core=True, mem_relax=0)
    assert info.value.param is None and "more nodes" in str(info.value)
