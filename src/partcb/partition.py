"""Partitions of the DOF into subdomains (Eq. 2) and the retained/ordinary split (Eq. 3).

A `Partition` is made explicitly (`Partition.from_sets`), automatically by METIS on
the node graph of K (`metis_partition`), or read from a user's file
(`read_partition_file`). `partition_report` summarises one for the user.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .model import ModelError, StructuralModel, parse_dofs
from .validate import integer

_log = logging.getLogger(__name__)

__all__ = [
    "Partition",
    "node_graph",
    "metis_partition",
    "read_partition_file",
    "partition_report",
    "format_partition_report",
]


@dataclass(frozen=True, eq=False)
class Partition:
    """Disjoint subdomains covering all DOF.

    Parameters
    ----------
    subdomain : ndarray of int, shape (N,)
        Subdomain index (0 .. N_s-1) of every DOF.
    method : str
        How the partition was made (``"explicit"``, ``"metis"``, ``"file"``).
    """

    subdomain: np.ndarray
    method: str = "explicit"

    def __post_init__(self) -> None:
        sub = np.asarray(self.subdomain, dtype=np.int64)
        if sub.ndim != 1 or sub.size == 0:
            raise ModelError("a partition needs one subdomain index per DOF")
        if sub.min() < 0:
            raise ModelError("subdomain indices must be non-negative")
        counts = np.bincount(sub)
        if np.any(counts == 0):
            raise ModelError(f"subdomain {int(np.flatnonzero(counts == 0)[0])} is empty")
        sub.setflags(write=False)
        object.__setattr__(self, "subdomain", sub)

    @classmethod
    def from_sets(cls, sets: Sequence[Sequence[int]], n_dof: int) -> Partition:
        """Build a partition from explicit DOF sets; they must be disjoint and cover all DOF.

        Parameters
        ----------
        sets : sequence of sequences of int
            DOF indices of each subdomain.
        n_dof : int
            Number of DOF of the model.

        Returns
        -------
        Partition
        """
        sub = np.full(n_dof, -1, dtype=np.int64)
        for i, s in enumerate(sets):
            s = np.asarray(s, dtype=np.int64)
            if s.size == 0:
                raise ModelError(f"subdomain {i} is empty")
            if s.min() < 0 or s.max() >= n_dof:
                raise ModelError(f"subdomain {i} has a DOF out of range 0..{n_dof - 1}")
            if np.any(sub[s] >= 0):
                j = int(s[np.flatnonzero(sub[s] >= 0)[0]])
                raise ModelError(f"DOF {j} is in subdomain {sub[j]} and in subdomain {i}")
            sub[s] = i
        if np.any(sub < 0):
            raise ModelError(f"DOF {int(np.flatnonzero(sub < 0)[0])} is in no subdomain")
        return cls(sub)

    @property
    def n_subdomains(self) -> int:
        """Number of subdomains N_s."""
        return int(self.subdomain.max()) + 1

    @property
    def n_dof(self) -> int:
        """Number of DOF covered."""
        return self.subdomain.size

    def dofs(self, i: int) -> np.ndarray:
        """DOF indices of subdomain ``i`` (``d_i``), ascending."""
        return np.flatnonzero(self.subdomain == i)

    @property
    def sizes(self) -> np.ndarray:
        """Number of DOF of each subdomain."""
        return np.bincount(self.subdomain)

    def boundary(self, K: sp.spmatrix) -> np.ndarray:
        """Boolean mask of boundary DOF ``d^b``: DOF coupled through K to another subdomain."""
        C = sp.coo_matrix(K)
        cross = self.subdomain[C.row] != self.subdomain[C.col]
        mask = np.zeros(self.n_dof, dtype=bool)
        mask[C.row[cross & (C.data != 0)]] = True
        return mask

    def balance(self) -> float:
        """Balance index: largest subdomain size over the mean size (1 = perfect)."""
        s = self.sizes
        return float(s.max() / s.mean())


def _dof_vertices(model: StructuralModel) -> tuple[np.ndarray, int]:
    """Graph vertex of every DOF: one vertex per node (``dof_nodes``), else one per DOF.

    DOF whose node is unknown (``dof_nodes == -1``) get a vertex of their own.
    Vertices are numbered by ascending node id, then by DOF index: deterministic.
    """
    n = model.n_dof
    if model.dof_nodes is None:
        return np.arange(n, dtype=np.int64), n
    nodes = model.dof_nodes
    known = nodes >= 0
    uniq, inv = np.unique(nodes[known], return_inverse=True)
    vertex = np.empty(n, dtype=np.int64)
    vertex[known] = inv
    vertex[~known] = uniq.size + np.arange(int((~known).sum()))
    return vertex, uniq.size + int((~known).sum())


def node_graph(model: StructuralModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The node graph of K in CSR form, as METIS wants it.

    Two nodes are adjacent when K couples any DOF of one to any DOF of the other.

    Parameters
    ----------
    model : StructuralModel

    Returns
    -------
    vertex : ndarray of int, shape (N,)
        Graph vertex (node) of every DOF.
    xadj, adjncy : ndarray of int
        CSR adjacency without self loops; vertex ``v`` is adjacent to
        ``adjncy[xadj[v]:xadj[v+1]]`` (both directions stored).
    vweights : ndarray of int
        Number of DOF of each vertex (METIS balances DOF, not nodes).
    """
    vertex, nv = _dof_vertices(model)
    n = model.n_dof
    P = sp.csr_matrix((np.ones(n), (vertex, np.arange(n))), shape=(nv, n))
    Kp = model.K.copy()
    Kp.data = np.ones_like(Kp.data)
    A = (P @ Kp @ P.T).tocsr()
    A = (A + A.T).tocsr()  # a K symmetric only to round-off may differ in pattern
    A.setdiag(0)
    A.eliminate_zeros()
    A.sort_indices()
    vweights = np.bincount(vertex, minlength=nv).astype(np.int64)
    return vertex, A.indptr.astype(np.int64), A.indices.astype(np.int64), vweights


def metis_partition(model: StructuralModel, n_subdomains: int, *, seed: int = 0) -> Partition:
    """Split the model into subdomains with METIS on the node graph of K (Eq. 2).

    All DOF of one node land in the same subdomain; vertices are weighted by their
    number of DOF so the subdomains balance DOF. The METIS random seed is fixed, so
    the same model gives the same partition.

    Parameters
    ----------
    model : StructuralModel
    n_subdomains : int
        Number of subdomains N_s (at least 1, at most the number of nodes).
    seed : int
        METIS random seed.

    Returns
    -------
    Partition
        With ``method="metis"``.

    Raises
    ------
    ModelError
        If ``n_subdomains`` is out of range, or METIS leaves a subdomain empty
        (a graph with fewer well-connected nodes than subdomains).
    """
    n_subdomains = int(n_subdomains)
    # a negative seed is METIS's "pick one": the partition would not be reproducible
    integer(seed, "seed", minimum=0)
    vertex, xadj, adjncy, vw = node_graph(model)
    nv = vw.size
    if n_subdomains < 1:
        raise ModelError(f"the number of subdomains must be at least 1, got {n_subdomains}")
    if n_subdomains > nv:
        raise ModelError(
            f"cannot split {nv} nodes into {n_subdomains} subdomains: a subdomain would be empty"
        )
    if n_subdomains == 1:
        return Partition(np.zeros(model.n_dof, dtype=np.int64), method="metis")
    try:
        import pymetis
    except ImportError:  # pragma: no cover - pymetis is an optional extra
        raise ModelError(
            "automatic partitioning needs pymetis (pip install 'partcb[metis]'); "
            "or give a partition file"
        ) from None
    opts = pymetis.Options(seed=int(seed))
    if hasattr(pymetis, "CSRAdjacency"):
        graph = {"adjacency": pymetis.CSRAdjacency(adj_starts=xadj, adjacent=adjncy)}
    else:  # pragma: no cover - pymetis < 2025.2
        graph = {"xadj": xadj, "adjncy": adjncy}
    res = pymetis.part_graph(n_subdomains, **graph, vweights=vw, options=opts)
    part = np.asarray(res[1], dtype=np.int64)
    counts = np.bincount(part, minlength=n_subdomains)
    if np.any(counts == 0):
        raise ModelError(
            f"METIS left subdomain {int(np.flatnonzero(counts == 0)[0])} empty when splitting "
            f"{nv} nodes into {n_subdomains}; use fewer subdomains"
        )
    sizes = counts.tolist()
    _log.info("METIS: %d graph vertices into %d subdomains of %s", nv, n_subdomains, sizes)
    return Partition(part[vertex], method="metis")


_HEADER = re.compile(r"^\s*(node|dof)\s*[,;\s]\s*(subdomain|part|domain)\w*\s*$", re.I)


def _subdomain_numbers(values: np.ndarray, where: str) -> np.ndarray:
    """Subdomain numbers as 0-based: files may count from 0 or from 1."""
    if values.size == 0:
        raise ModelError(f"{where}: no subdomain numbers")
    if values.min() < 0:
        raise ModelError(f"{where}: negative subdomain number {int(values.min())}")
    return values - 1 if values.min() == 1 else values


def read_partition_file(path: str | os.PathLike, model: StructuralModel) -> Partition:
    """Read a user-given partition: DOF or node -> subdomain.

    Formats
    -------
    - ``.npy``: an integer vector, one subdomain number per DOF (length N) or per
      node (length = number of nodes, in ascending node id);
    - text/CSV with a header line ``node,subdomain`` or ``dof,subdomain`` (separator:
      comma, semicolon or blanks) followed by ``id number`` pairs; a ``dof`` may be an
      index or a ``node:direction`` label; without a header, pairs are ``dof,subdomain``;
    - text with one integer per line and no header: a vector as for ``.npy``.

    ``#`` starts a comment. Subdomain numbers may start at 0 or at 1; every number
    from the first to the last must be used (no empty subdomain).

    Parameters
    ----------
    path : path-like
    model : StructuralModel
        The model the partition is for (sizes, node ids, labels).

    Returns
    -------
    Partition
        With ``method="file"``.

    Raises
    ------
    ModelError
        Naming the file (and line) on anything malformed or inconsistent.
    """
    path = os.fspath(path)
    name = os.path.basename(path)
    vertex, nv = _dof_vertices(model)
    try:
        if path.endswith(".npy"):
            vec = np.asarray(np.load(path, allow_pickle=False))
        else:
            with open(path, encoding="utf-8") as fh:
                lines = fh.read().splitlines()
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"partition file {name}: cannot read it ({exc})") from None
    if path.endswith(".npy"):
        return _from_vector(vec, model, vertex, nv, name)
    rows = [(k + 1, ln.split("#", 1)[0].strip()) for k, ln in enumerate(lines)]
    rows = [(k, ln) for k, ln in rows if ln]
    if not rows:
        raise ModelError(f"partition file {name}: empty")
    m = _HEADER.match(rows[0][1])
    pairs = len([p for p in re.split(r"[,;\s]+", rows[0][1]) if p]) == 2
    if m is None and not pairs:
        vals = []
        for k, ln in rows:
            if not re.fullmatch(r"[+-]?\d+", ln):
                raise ModelError(
                    f"partition file {name}, line {k}: expected one integer subdomain number "
                    f"(or a header 'node,subdomain' / 'dof,subdomain'), got {ln!r}"
                )
            vals.append(int(ln))
        return _from_vector(np.asarray(vals, dtype=np.int64), model, vertex, nv, name)
    # headerless two-column lines are the natural 'dof subdomain' pairs
    kind = m.group(1).lower() if m is not None else "dof"
    data = rows[1:] if m is not None else rows
    ids, subs = [], []
    for k, ln in data:
        parts = [p for p in re.split(r"[,;\s]+", ln) if p]
        if len(parts) != 2 or not re.fullmatch(r"[+-]?\d+", parts[1]):
            raise ModelError(
                f"partition file {name}, line {k}: expected '{kind} subdomain', got {ln!r}"
            )
        ids.append(parts[0])
        subs.append(int(parts[1]))
    subs = _subdomain_numbers(np.asarray(subs, dtype=np.int64), f"partition file {name}")
    sub = np.full(model.n_dof, -1, dtype=np.int64)
    if kind == "dof":
        for (k, _), item, s in zip(data, ids, subs, strict=True):
            try:
                (i,) = parse_dofs(model, [item])
            except ModelError as exc:
                raise exc.within(f"partition file {name}, line {k}") from None
            if sub[i] >= 0 and sub[i] != s:
                raise ModelError(f"partition file {name}, line {k}: DOF {item} listed twice")
            sub[i] = s
    else:
        if model.dof_nodes is None:
            raise ModelError(
                f"partition file {name}: the model has no node numbers; use 'dof,subdomain'"
            )
        node_sub: dict[int, int] = {}
        for (k, _), item, s in zip(data, ids, subs, strict=True):
            if not re.fullmatch(r"[+-]?\d+", item):
                raise ModelError(f"partition file {name}, line {k}: bad node id {item!r}")
            nd = int(item)
            if nd in node_sub and node_sub[nd] != s:
                raise ModelError(f"partition file {name}, line {k}: node {nd} listed twice")
            node_sub[nd] = int(s)
        known = set(np.unique(model.dof_nodes[model.dof_nodes >= 0]).tolist())
        extra = sorted(set(node_sub) - known)
        if extra:
            raise ModelError(f"partition file {name}: node {extra[0]} is not in the model")
        sub = np.array([node_sub.get(int(nd), -1) for nd in model.dof_nodes], dtype=np.int64)
    if np.any(sub < 0):
        i = int(np.flatnonzero(sub < 0)[0])
        raise ModelError(
            f"partition file {name}: DOF {model.labels[i]} (index {i}) has no subdomain "
            f"({int((sub < 0).sum())} DOF unassigned)"
        )
    return _file_partition(sub, name)


def _file_partition(sub: np.ndarray, name: str) -> Partition:
    try:
        return Partition(sub, method="file")
    except ModelError as exc:
        raise exc.within(f"partition file {name}") from None


def _from_vector(vec, model: StructuralModel, vertex: np.ndarray, nv: int, name: str) -> Partition:
    if vec.ndim != 1 or not np.issubdtype(vec.dtype, np.integer):
        raise ModelError(
            f"partition file {name}: expected a 1-D integer vector, got {vec.dtype} {vec.shape}"
        )
    vec = _subdomain_numbers(vec.astype(np.int64), f"partition file {name}")
    if vec.size == model.n_dof:
        sub = vec
    elif vec.size == nv:
        sub = vec[vertex]
    else:
        raise ModelError(
            f"partition file {name}: {vec.size} entries, but the model has {model.n_dof} DOF "
            f"and {nv} nodes"
        )
    return _file_partition(sub, name)


def partition_report(partition: Partition, model: StructuralModel) -> dict:
    """Sizes, boundary sizes and balance of a partition (JSON-serialisable).

    Parameters
    ----------
    partition : Partition
    model : StructuralModel

    Returns
    -------
    dict
        ``method``, ``n_subdomains``, ``sizes`` (DOF per subdomain), ``nodes`` (nodes
        per subdomain), ``boundary`` (boundary DOF per subdomain, `Partition.boundary`),
        ``n_boundary`` (total) and ``balance`` (largest size over mean size,
        `Partition.balance`; 1 is perfect).
    """
    if partition.n_dof != model.n_dof:
        raise ModelError(
            f"the partition covers {partition.n_dof} DOF but the model has {model.n_dof}"
        )
    ns = partition.n_subdomains
    bmask = partition.boundary(model.K)
    vertex, _ = _dof_vertices(model)
    nodes = [int(np.unique(vertex[partition.subdomain == i]).size) for i in range(ns)]
    return {
        "method": partition.method,
        "n_subdomains": ns,
        "sizes": partition.sizes.tolist(),
        "nodes": nodes,
        "boundary": np.bincount(partition.subdomain[bmask], minlength=ns).tolist(),
        "n_boundary": int(bmask.sum()),
        "balance": partition.balance(),
    }


def format_partition_report(report: dict) -> str:
    """A short text table of `partition_report` for the CLI."""
    lines = [
        f"partition ({report['method']}): {report['n_subdomains']} "
        f"subdomain{'' if report['n_subdomains'] == 1 else 's'}, "
        f"balance {report['balance']:.3f}, {report['n_boundary']} boundary DOF",
        "  subdomain     DOF   nodes  boundary",
    ]
    for i, (n, nd, b) in enumerate(
        zip(report["sizes"], report["nodes"], report["boundary"], strict=True)
    ):
        lines.append(f"  {i:9d} {n:7d} {nd:7d} {b:9d}")
    return "\n".join(lines)
