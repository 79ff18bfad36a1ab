"""``partcb.parallel``: serial, process-parallel and Dask runs of the subdomain stage
give the same ROM."""

import json
import logging
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from partcb.methods.partitioned import partitioned_basis
from partcb.parallel import ExecutorError, make_executor
from partcb.partition import Partition
from partcb.rom import project
from partcb.truss import lattice_truss

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def case():
    # 4 slabs of 720-810 DOF (sparse shift-invert eigen-solves), 6 retained DOF
    model = lattice_truss(36, 6, 5)
    x = model.node_coords[model.dof_nodes, 0]
    part = Partition(np.searchsorted([9.0, 18.0, 27.0], x, side="right"))
    tip = np.flatnonzero(x == 35.0)
    retained = np.concatenate([tip[[0, 5, 40, 89]], np.flatnonzero(x == 17.0)[[2, 31]]])
    return model, part, retained


@pytest.fixture(scope="module")
def serial(case):
    model, part, retained = case
    with make_executor(jobs=1) as ex:
        assert ex is None
        basis = partitioned_basis(model, part, [10, 9, 8, 7], retained=retained, executor=ex)
    return basis, project(model, basis, method="partitioned")


def _same(basis, rom, serial):
    ref_basis, ref_rom = serial
    assert basis.T.shape == ref_basis.T.shape
    assert np.abs(basis.T - ref_basis.T).max() <= 1e-12 * np.abs(ref_basis.T).max()
    # eigenvalues to 1e-12 of the largest: the round-off bound of a backward-stable eigh
    # (a different thread count in BLAS may change the last bits, nothing more)
    w, w_ref = rom.omega2, ref_rom.omega2
    assert np.abs(w - w_ref).max() <= 1e-12 * np.abs(w_ref).max()
    for w, w_ref in zip(
        basis.info["subdomain_omega2"], ref_basis.info["subdomain_omega2"], strict=True
    ):
        np.testing.assert_allclose(w, w_ref, rtol=1e-12)


def test_process_pool_gives_the_serial_result(case, serial):
    model, part, retained = case
    with make_executor(jobs=2) as ex:
        assert isinstance(ex, ProcessPoolExecutor)
        basis = partitioned_basis(model, part, [10, 9, 8, 7], retained=retained, executor=ex)
        # each of the 2 workers on this machine's cores runs BLAS/MKL single-threaded
        # (cores // jobs), so that they do not oversubscribe the cores
        want = str(max(1, (os.cpu_count() or 1) // 2))
        envs = [ex.submit(os.getenv, "MKL_NUM_THREADS").result() for _ in range(4)]
        assert envs == [want] * 4
    _same(basis, project(model, basis, method="partitioned"), serial)
    assert [len(w) for w in basis.info["subdomain_omega2"]] == [10, 9, 8, 7]


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        processes=True,
        threads_per_worker=1,
        dashboard_address=None,
        host="127.0.0.1",
        silence_logs=logging.CRITICAL,
    ) as cluster:
        yield cluster


def test_dask_client_gives_the_serial_result(case, serial, dask_cluster):
    from distributed import Client, get_task_stream

    model, part, retained = case
    with Client(dask_cluster) as client:
        with make_executor(dask=client) as ex, get_task_stream(client) as ts:
            basis = partitioned_basis(model, part, [10, 9, 8, 7], retained=retained, executor=ex)
        assert client.status == "running"  # a client we were given is left open
        # the 4 subdomain tasks really ran on the cluster, spread over its 2 workers
        assert len(ts.data) == 4
        assert len({t["worker"] for t in ts.data}) == 2
    _same(basis, project(model, basis, method="partitioned"), serial)


def test_dask_scheduler_address_gives_the_serial_result(case, serial, dask_cluster):
    model, part, retained = case
    address = dask_cluster.scheduler_address
    assert address.startswith("tcp://127.0.0.1:")
    with make_executor(jobs=4, dask=address) as ex:  # jobs is ignored with Dask
        basis = partitioned_basis(model, part, [10, 9, 8, 7], retained=retained, executor=ex)
    _same(basis, project(model, basis, method="partitioned"), serial)


def test_bad_jobs_and_dask_arguments_are_refused():
    with pytest.raises(ValueError, match="jobs must be a positive integer"):
        with make_executor(jobs=0):
            pass
    with pytest.raises(ValueError, match="scheduler address or a distributed.Client"):
        with make_executor(dask=3.5):
            pass
    assert issubclass(ExecutorError, RuntimeError)


def test_benchmark_smoke_run_writes_the_json_record(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "scaling.py"), "--sizes", "2e3"]
        + ["--json", str(out), "--default-timeout", "120"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    (rec,) = json.loads(out.read_text())
    for key in (
        "n_dof",
        "n_r",
        "t_build",
        "t_factor",
        "t_eigsh_same_solver",
        "t_eigsh_default",
        "peak_mem_mb",
        "factor_mb",
        "eig_err20",
        "t_sub_dask1",
        "t_sub_dask2",
        "ratio_build_factor",
        "ratio_build_eigsh",
    ):
        assert key in rec
    assert 1800 < rec["n_dof"] < 2200
    assert rec["n_r"] == 100  # 96 modes over 4 subdomains + 4 actuator DOF
    assert set(rec["times_s"]) >= {"factor_K_oo", "subdomain_modes", "solve_T", "project"}
    assert rec["t_eigsh_default"] > 0 and rec["t_sub_dask2"] > 0
    assert 0 < rec["eig_err20"] < 0.1  # the ROM's lowest 20 eigenvalues vs eigsh's
    assert rec["peak_mem_mb"] > 10 and rec["factor_mb"] > 0
    assert "| N | N_s | N_r |" in proc.stdout
