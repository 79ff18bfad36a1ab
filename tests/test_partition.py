"""``partcb.partition``: METIS partitioning, partition files and the partition report."""

import numpy as np
import pytest
import scipy.sparse as sp

import partcb
from partcb import ModelError, StructuralModel
from partcb.partition import (
    Partition,
    format_partition_report,
    metis_partition,
    node_graph,
    partition_report,
    read_partition_file,
)


@pytest.fixture(scope="module")
def lattice():
    return partcb.lattice_truss(8, 3, 3)


def _check_valid(part, model, n_sub):
    sub = part.subdomain
    assert sub.shape == (model.n_dof,)  # one subdomain per DOF: disjoint by construction
    assert set(np.unique(sub)) == set(range(n_sub))  # no empty subdomain
    assert sum(part.dofs(i).size for i in range(n_sub)) == model.n_dof  # covers all DOF
    assert np.array_equal(
        np.sort(np.concatenate([part.dofs(i) for i in range(n_sub)])), np.arange(model.n_dof)
    )


@pytest.mark.parametrize("n_sub", [2, 4, 7])
def test_metis_valid_nodes_together_deterministic(lattice, n_sub):
    part = metis_partition(lattice, n_sub)
    _check_valid(part, lattice, n_sub)
    assert part.method == "metis"
    for node in np.unique(lattice.dof_nodes):
        assert np.unique(part.subdomain[lattice.dof_nodes == node]).size == 1
    # same input, same output (also from an equal but distinct model object)
    again = metis_partition(lattice.with_(), n_sub)
    assert np.array_equal(part.subdomain, again.subdomain)
    # balanced by DOF: METIS' default imbalance tolerance is 3 %, one node is 3 DOF
    assert part.balance() < 1.03 + 3 * n_sub / lattice.n_dof


def test_metis_cuts_few_edges(lattice):
    part = metis_partition(lattice, 4)
    rng = np.random.default_rng(0)
    nodes = np.unique(lattice.dof_nodes)
    rand = rng.permutation(np.arange(nodes.size) % 4)[np.searchsorted(nodes, lattice.dof_nodes)]

    def cut(sub):  # coupling entries of K between subdomains
        C = lattice.K.tocoo()
        return int(np.sum(sub[C.row] != sub[C.col]))

    # three slab interfaces along x are the best one can do here: 918 couplings
    x = lattice.node_coords[np.searchsorted(lattice.node_ids, lattice.dof_nodes), 0]
    slabs = np.digitize(x, [2.5, 4.5, 6.5])
    assert cut(part.subdomain) <= 1.1 * cut(slabs)
    assert cut(part.subdomain) < 0.7 * cut(rand)


def test_node_graph_matches_dense_reference(lattice):
    vertex, xadj, adjncy, vw = node_graph(lattice)
    K = lattice.K.toarray() != 0
    nv = vw.size
    ref = np.zeros((nv, nv), dtype=bool)
    for i, j in zip(*np.nonzero(K), strict=True):
        if vertex[i] != vertex[j]:
            ref[vertex[i], vertex[j]] = True
    got = np.zeros((nv, nv), dtype=bool)
    for v in range(nv):
        got[v, adjncy[xadj[v] : xadj[v + 1]]] = True
    assert np.array_equal(got, ref)
    assert not any(v in adjncy[xadj[v] : xadj[v + 1]] for v in range(nv))  # no self loops
    assert np.all(vw == 3)


def test_metis_without_node_numbers_partitions_dofs(lattice):
    bare = StructuralModel(K=lattice.K, M=lattice.M)  # each DOF is its own vertex
    part = metis_partition(bare, 3)
    _check_valid(part, bare, 3)
    assert np.array_equal(part.subdomain, metis_partition(bare, 3).subdomain)


def test_metis_one_part_and_too_many_or_zero_parts(lattice):
    assert np.all(metis_partition(lattice, 1).subdomain == 0)
    with pytest.raises(ModelError, match="subdomain would be empty"):
        metis_partition(lattice, 64)  # 63 free nodes (9 of 72 clamped)
    with pytest.raises(ModelError, match="at least 1"):
        metis_partition(lattice, 0)


def test_report_boundary_and_sizes_match_an_independent_count(lattice):
    part = metis_partition(lattice, 3)
    rep = partition_report(part, lattice)
    K = lattice.K.toarray()
    sub = part.subdomain
    boundary = np.array([np.any((K[i] != 0) & (sub != sub[i])) for i in range(lattice.n_dof)])
    assert rep["boundary"] == [int(boundary[sub == i].sum()) for i in range(3)]
    assert rep["sizes"] == np.bincount(sub).tolist()
    assert rep["nodes"] == [int(s) // 3 for s in rep["sizes"]]
    assert rep["balance"] == pytest.approx(max(rep["sizes"]) / np.mean(rep["sizes"]))
    text = format_partition_report(rep)
    assert "balance" in text and len(text.splitlines()) == 2 + 3


# ---------------------------------------------------------------- partition files
def test_read_node_partition_file_one_based(tmp_path, lattice):
    nodes = np.unique(lattice.dof_nodes)
    want = (np.arange(nodes.size) * 3) // nodes.size
    f = tmp_path / "p.csv"
    f.write_text(
        "# my partition\nnode,subdomain\n"
        + "".join(f"{n},{s + 1}\n" for n, s in zip(nodes, want, strict=True))
    )  # 1-based
    part = read_partition_file(f, lattice)
    assert part.method == "file"
    assert np.array_equal(part.subdomain, want[np.searchsorted(nodes, lattice.dof_nodes)])


def test_read_dof_file_with_labels_and_vectors(tmp_path, lattice):
    sub = (np.arange(lattice.n_dof) * 3) // lattice.n_dof
    labels = lattice.labels
    f = tmp_path / "p.txt"
    f.write_text(
        "dof subdomain\n" + "".join(f"{labels[i] if i % 2 else i} {s}\n" for i, s in enumerate(sub))
    )
    assert np.array_equal(read_partition_file(f, lattice).subdomain, sub)
    # headerless 'dof,subdomain' lines are read as such
    f.write_text("".join(f"{i},{s}\n" for i, s in enumerate(sub)))
    assert np.array_equal(read_partition_file(f, lattice).subdomain, sub)
    np.save(tmp_path / "v.npy", sub)
    assert np.array_equal(read_partition_file(tmp_path / "v.npy", lattice).subdomain, sub)
    per_node = np.arange(63) % 2
    (tmp_path / "n.txt").write_text("\n".join(map(str, per_node)))
    got = read_partition_file(tmp_path / "n.txt", lattice).subdomain
    assert np.array_equal(got, np.repeat(per_node, 3))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("node,subdomain\n0,0\n1,x\n", r"p.csv, line 3"),
        ("node,subdomain\n99999,0\n", "node 99999 is not in the model"),
        ("node,subdomain\n9,0\n", "has no subdomain"),
        ("dof,subdomain\n0,0\n0,1\n", "listed twice"),
        ("dof,subdomain\n0:QQ,0\n", r"line 2: unknown DOF label"),
        ("", "empty"),
        ("1\n2\n", "2 entries"),
    ],
)
def test_bad_partition_file_line_names_the_file(tmp_path, lattice, text, match):
    f = tmp_path / "p.csv"
    f.write_text(text)
    with pytest.raises(ModelError, match=match) as info:
        read_partition_file(f, lattice)
    assert "p.csv" in str(info.value)


def test_partition_file_with_an_empty_subdomain_is_refused(tmp_path, lattice):
    sub = np.where(np.arange(lattice.n_dof) < 100, 0, 2)  # no subdomain 1
    np.save(tmp_path / "gap.npy", sub)
    with pytest.raises(ModelError, match="gap.npy: subdomain 1 is empty"):
        read_partition_file(tmp_path / "gap.npy", lattice)


def test_corrupt_or_float_partition_npy_is_refused(tmp_path, lattice):
    (tmp_path / "bad.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(ModelError, match="bad.npy: cannot read"):
        read_partition_file(tmp_path / "bad.npy", lattice)
    np.save(tmp_path / "float.npy", np.zeros(lattice.n_dof))
    with pytest.raises(ModelError, match="integer vector"):
        read_partition_file(tmp_path / "float.npy", lattice)


def test_report_refuses_a_partition_of_another_size(lattice):
    with pytest.raises(ModelError, match="covers"):
        partition_report(Partition(np.zeros(5, int)), lattice)


def test_metis_splits_a_disconnected_graph_without_empty_parts():
    # two separate blocks: METIS must still split without an empty part
    K = sp.block_diag([sp.diags([2.0] * 6) - sp.eye(6, k=1) - sp.eye(6, k=-1)] * 2).tocsr()
    model = StructuralModel(K=K, M=sp.eye(12).tocsr())
    _check_valid(metis_partition(model, 2), model, 2)
