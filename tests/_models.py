"""Small free-free truss beams shared by several test modules."""

from __future__ import annotations

import numpy as np

from partcb.truss import truss_model


def free_truss(
    n_sec: int = 10,
    *,
    bay: float = 1.0,
    width: float = 1.0,
    tip_mass: float = 0.0,
    copies: int = 1,
    E: float = 1e7,
    A: float = 1e-3,
    rho: float = 2700.0,
):
    """A free-free space truss beam like the paper's: ``n_sec`` square sections, none clamped.

    Every section has 4 battens and 1 diagonal, every bay 4 longerons and 4 face
    diagonals (alternating), so the free structure is stiff: exactly six rigid-body
    modes. ``3 * 4 * n_sec`` DOF. ``copies`` places that many unconnected copies
    side by side (6 rigid-body modes each). ``E, A, rho``: the members' properties.
    """
    square = np.array([[0.0, 0.0], [width, 0.0], [width, width], [0.0, width]])
    coords = np.array([[x, y, s * bay] for s in range(n_sec) for x, y in square])

    def node(s, c):
        return 4 * s + (c % 4)

    members = []
    for s in range(n_sec):
        members += [(node(s, c), node(s, c + 1)) for c in range(4)]
        members.append((node(s, 0), node(s, 2)) if s % 2 else (node(s, 1), node(s, 3)))
    for s in range(n_sec - 1):
        members += [(node(s, c), node(s + 1, c)) for c in range(4)]
        for c in range(4):
            a, b = (c, c + 1) if s % 2 == 0 else (c + 1, c)
            members.append((node(s, a), node(s + 1, b)))
    members = np.array(members)
    n0 = len(coords)
    for k in range(1, copies):
        coords = np.vstack([coords, coords[:n0] + [3.0 * width * k, 0.0, 0.0]])
        members = np.vstack([members, members[: len(members) // k] + n0 * k])
    masses = {node(n_sec - 1, c): tip_mass for c in range(4)} if tip_mass else None
    return truss_model(
        coords,
        members,
        E=E,
        A=A,
        rho=rho,
        point_masses=masses,
        clamped=(),
        name=f"free truss {n_sec} sections",
    )
