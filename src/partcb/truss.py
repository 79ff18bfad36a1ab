"""Space trusses of pin-jointed bars: the paper's 84-DOF truss and 3-D bar lattices.

Each node has three translational DOF (UX, UY, UZ). Bars get the usual axial
stiffness ``EA/L n n'``; mass is lumped, half of each member's mass to each end, plus
point masses at nodes. Clamped nodes lose their DOF.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp

from .model import ModelError, StructuralModel

__all__ = ["truss_model", "paper_truss", "PaperTruss", "lattice_truss"]


def truss_model(
    coords: np.ndarray,
    members: np.ndarray,
    *,
    E: float,
    A: float,
    rho: float,
    point_masses: Mapping[int, float] | None = None,
    clamped: Sequence[int] = (),
    node_ids: Sequence[int] | None = None,
    mass: Literal["lumped", "consistent"] = "lumped",
    name: str = "truss",
) -> StructuralModel:
    """Assemble K and M (lumped or consistent) of a 3-D pin-jointed truss.

    Parameters
    ----------
    coords : array, shape (n_nodes, 3)
        Node coordinates [m].
    members : array of int, shape (n_members, 2)
        End nodes of each bar (row indices into ``coords``).
    E, A, rho : float
        Young's modulus [N/m^2], cross-section area [m^2], density [kg/m^3].
    point_masses : mapping node index -> mass [kg], optional
        Added masses, on all three translations of the node.
    clamped : sequence of int
        Node indices whose DOF are removed.
    node_ids : sequence of int, optional
        External node ids (default: the row index).
    mass : {"lumped", "consistent"}
        Bar mass: half to each end (the paper's assumption), or the consistent bar
        matrix ``rho A L / 6 [[2I, I], [I, 2I]]``. Point masses are lumped either way.
    name : str
        Name of the model.

    Returns
    -------
    StructuralModel
        With DOF labels ``node:UX|UY|UZ`` and node coordinates.
    """
    coords = np.asarray(coords, dtype=float)
    members = np.asarray(members, dtype=np.int64)
    n_nodes = coords.shape[0]
    if members.size and (members.min() < 0 or members.max() >= n_nodes):
        raise ModelError("a member refers to a node that does not exist")
    d = coords[members[:, 1]] - coords[members[:, 0]]
    L = np.linalg.norm(d, axis=1)
    if np.any(L <= 0):
        raise ModelError(f"member {int(np.argmin(L))} has zero length")
    u = d / L[:, None]
    k = E * A / L
    # element matrix k [[nn', -nn'], [-nn', nn']] in global DOF 3*node + dir
    nn = u[:, :, None] * u[:, None, :] * k[:, None, None]
    ke = np.zeros((len(members), 6, 6))
    ke[:, :3, :3] = nn
    ke[:, 3:, 3:] = nn
    ke[:, :3, 3:] = -nn
    ke[:, 3:, :3] = -nn
    dofs = np.concatenate(
        [3 * members[:, [0]] + np.arange(3), 3 * members[:, [1]] + np.arange(3)], 1
    )
    rows = np.repeat(dofs, 6, axis=1).ravel()
    cols = np.tile(dofs, (1, 6)).ravel()
    N = 3 * n_nodes
    K = sp.coo_matrix((ke.ravel(), (rows, cols)), shape=(N, N)).tocsr()
    if mass not in ("lumped", "consistent"):
        raise ModelError(f"mass must be 'lumped' or 'consistent', got {mass!r}")
    m_bar = rho * A * L
    if mass == "consistent":
        me = np.kron(np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0, np.eye(3))
        M_bars = sp.coo_matrix(
            ((m_bar[:, None, None] * me).ravel(), (rows, cols)), shape=(N, N)
        ).tocsr()
        m_bar = np.zeros_like(m_bar)
    else:
        M_bars = sp.csr_matrix((N, N))
    m_node = np.zeros(n_nodes)
    np.add.at(m_node, members[:, 0], 0.5 * m_bar)
    np.add.at(m_node, members[:, 1], 0.5 * m_bar)
    for node, m in (point_masses or {}).items():
        m_node[node] += m
    m_dof = np.repeat(m_node, 3)
    free_node = np.ones(n_nodes, dtype=bool)
    free_node[list(clamped)] = False
    free = np.repeat(free_node, 3)
    idx = np.flatnonzero(free)
    K = K[idx][:, idx]
    M = (M_bars[idx][:, idx] + sp.diags(m_dof[idx])).tocsr()
    ids = np.arange(n_nodes) if node_ids is None else np.asarray(node_ids, dtype=np.int64)
    dirs = np.tile(np.array(["UX", "UY", "UZ"]), n_nodes)[idx]
    return StructuralModel(
        K=K,
        M=M,
        dof_nodes=np.repeat(ids, 3)[idx],
        dof_dirs=tuple(dirs),
        node_ids=ids,
        node_coords=coords,
        name=name,
    )


@dataclass(frozen=True, eq=False)
class PaperTruss:
    """The paper's truss with what its experiments need besides the model.

    Attributes
    ----------
    model : StructuralModel
        84 DOF, ``B0`` = the four tip forces (one input, p = 1000 N each per unit u),
        ``S1`` = the horizontal displacement ``u_a`` of node a.
    subdomains : tuple of ndarray
        DOF of subdomain 1 (36) and subdomain 2 (48).
    actuator_dofs : ndarray
        The 4 actuator DOF (all in subdomain 2).
    node_a_dof : int
        DOF index of ``u_a``.
    members : ndarray
        Member connectivity (node index pairs), for plotting.
    """

    model: StructuralModel
    subdomains: tuple[np.ndarray, ...]
    actuator_dofs: np.ndarray
    node_a_dof: int
    members: np.ndarray


def paper_truss(
    bay: float = 1.0,
    width: float = 1.0,
    *,
    E: float = 1e7,
    A: float = 1e-3,
    rho: float = 2700.0,
    added_mass: float = 100.0,
    force: float = 1000.0,
    force_dir: str = "UX",
    node_a: int = 0,
    diagonals: str = "alternate",
    mass: Literal["lumped", "consistent"] = "lumped",
) -> PaperTruss:
    """The 84-DOF space truss of Liu & Onoda, reconstructed (``docs/theory.md``, section 10).

    Eight square cross-sections of four nodes along the vertical z axis, the root
    section (z = 0) clamped. Every free section has four edge battens and one
    diagonal, every bay four longerons and four face diagonals: 32 nodes, 91
    members, 84 DOF. Four ``added_mass`` masses sit on the third free section; four
    step forces of ``force`` newtons act at the tip nodes in ``force_dir``.

    Parameters
    ----------
    bay, width : float
        Bay length and section width [m] (not given in the paper; 1 m by default).
    E, A, rho : float
        Member properties of the paper (N/m^2, m^2, kg/m^3).
    added_mass : float
        Each of the four added masses [kg].
    force : float
        Amplitude of each tip force [N].
    force_dir : {"UX", "UY", "UZ"}
        Direction of the tip forces (default horizontal, UX).
    node_a : int
        Which tip node (0-3) is node a; ``u_a`` is its displacement in ``force_dir``.
    diagonals : {"alternate", "same"}
        Face-diagonal pattern: alternating from bay to bay, or all the same way.
    mass : {"lumped", "consistent"}
        Member mass model (the paper assumes lumped).

    Returns
    -------
    PaperTruss
    """
    if force_dir not in ("UX", "UY", "UZ"):
        raise ModelError(f"force_dir must be UX, UY or UZ, got {force_dir!r}")
    if diagonals not in ("alternate", "same"):
        raise ModelError(f"diagonals must be 'alternate' or 'same', got {diagonals!r}")
    n_sec, per = 8, 4
    square = np.array([[0.0, 0.0], [width, 0.0], [width, width], [0.0, width]])
    coords = np.array([[x, y, s * bay] for s in range(n_sec) for x, y in square])
    node = lambda s, c: per * s + (c % per)  # noqa: E731
    members = []
    for s in range(1, n_sec):
        members += [(node(s, c), node(s, c + 1)) for c in range(per)]  # battens
        members.append((node(s, 0), node(s, 2)) if s % 2 else (node(s, 1), node(s, 3)))
    for s in range(n_sec - 1):
        members += [(node(s, c), node(s + 1, c)) for c in range(per)]  # longerons
        flip = diagonals == "alternate" and s % 2 == 1
        for c in range(per):
            a, b = (c, c + 1) if not flip else (c + 1, c)
            members.append((node(s, a), node(s + 1, b)))
    members = np.array(members)
    masses = {node(3, c): added_mass for c in range(per)}
    base = truss_model(
        coords,
        members,
        E=E,
        A=A,
        rho=rho,
        point_masses=masses,
        clamped=[node(0, c) for c in range(per)],
        mass=mass,
        name="Liu-Onoda space truss",
    )
    labels = base.labels
    col = {lab: i for i, lab in enumerate(labels)}
    act = np.array([col[f"{node(n_sec - 1, c)}:{force_dir}"] for c in range(per)])
    B0 = sp.csr_matrix((np.full(per, force), (act, np.zeros(per, int))), shape=(base.n_dof, 1))
    a_dof = col[f"{node(n_sec - 1, node_a)}:{force_dir}"]
    S1 = sp.csr_matrix(([1.0], ([0], [a_dof])), shape=(1, base.n_dof))
    model = base.with_(B0=B0, S1=S1, S2=None)
    # subdomain 1: free sections 1-3 (12 nodes, 36 DOF); subdomain 2: sections 4-7
    sub1 = np.flatnonzero(base.dof_nodes < node(4, 0))
    sub2 = np.flatnonzero(base.dof_nodes >= node(4, 0))
    return PaperTruss(model, (sub1, sub2), np.sort(act), int(a_dof), members)


def lattice_truss(
    nx: int,
    ny: int,
    nz: int,
    *,
    spacing: float = 1.0,
    E: float = 7e10,
    A: float = 1e-4,
    rho: float = 2700.0,
    clamped: bool = True,
    name: str | None = None,
) -> StructuralModel:
    """A 3-D bar lattice of ``nx*ny*nz`` nodes clamped on its ``x = 0`` face.

    Every cube cell has its 12 edges and 4 body diagonals (statically stiff), so the
    model is positive definite once clamped. About ``3*nx*ny*nz`` DOF.

    Parameters
    ----------
    nx, ny, nz : int
        Nodes along each axis (``nx >= 2``).
    spacing : float
        Cell size [m].
    E, A, rho : float
        Bar properties.
    clamped : bool
        Clamp the ``x = 0`` face; ``False`` gives a free-free lattice (six rigid-body
        modes, ``3*nx*ny*nz`` DOF).
    name : str, optional
        Model name.

    Returns
    -------
    StructuralModel
    """
    if min(nx, ny, nz) < 2:
        raise ModelError("a lattice needs at least 2 nodes along each axis")
    ids = np.arange(nx * ny * nz).reshape(nx, ny, nz)
    gx, gy, gz = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    coords = spacing * np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()]).astype(float)
    pairs = []
    for off in [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1), (1, -1, 1), (1, 1, -1), (1, -1, -1)]:
        a = ids[
            : nx - max(off[0], 0),
            max(-off[1], 0) : ny - max(off[1], 0),
            max(-off[2], 0) : nz - max(off[2], 0),
        ]
        b = ids[
            max(off[0], 0) :,
            max(off[1], 0) : ny + min(off[1], 0),
            max(off[2], 0) : nz + min(off[2], 0),
        ]
        pairs.append(np.column_stack([a.ravel(), b.ravel()]))
    members = np.concatenate(pairs)
    return truss_model(
        coords,
        members,
        E=E,
        A=A,
        rho=rho,
        clamped=ids[0].ravel() if clamped else (),
        name=name or f"lattice {nx}x{ny}x{nz}",
    )
