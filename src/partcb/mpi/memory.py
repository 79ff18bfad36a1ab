"""Memory figures of a rank and the check that refuses a factorization that cannot fit."""

from __future__ import annotations

import os
import resource
import sys

from ..errors import OutOfMemoryError, option

__all__ = ["OUT_OF_CORE", "peak_rss_mb", "mem_available_mb", "check_memory"]

#: The message field of the out-of-core option: ``--out-of-core MB`` in the CLI, the
#: `partcb.linalg.out_of_core` context in Python (no function takes it as a keyword).
OUT_OF_CORE = option("out_of_core", metavar="MB", python="partcb.linalg.out_of_core(MB)")


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, in MB (worker processes apart)."""
    # ru_maxrss is in kilobytes on Linux (bytes on macOS)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0**2 if sys.platform == "darwin" else 1024.0)


def mem_available_mb() -> float | None:
    """Memory this node can still give, in MB (``MemAvailable``); None if unknown.

    ``PARTCB_MEM_AVAILABLE_MB`` overrides it (a batch job's limit that the node's figure
    does not show, or a test).
    """
    env = os.environ.get("PARTCB_MEM_AVAILABLE_MB")
    if env:
        return float(env)
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def check_memory(reps: list[dict], out_of_core: bool, mem_relax: int) -> None:
    """Refuse a factorization that MUMPS's analysis says will not fit in memory.

    Without this the OOM killer ends the job minutes later with no word of why. The
    estimates include the ``ICNTL(14)`` relaxation, which is mostly never touched: it is
    taken off, so only a factorization that needs more than the node has is refused.

    Raises
    ------
    OutOfMemoryError
        A node has less memory than its ranks need; in core, the message suggests
        factoring out of core (``error.param`` is then ``"out_of_core"``).
    """
    key = "est_ooc_mb" if out_of_core else "est_incore_mb"
    nodes: dict[str, list] = {}
    for r in reps:
        est, avail = r.get(key), r.get("mem_available_mb")
        if est is None or avail is None or est <= 0:
            continue
        node = nodes.setdefault(r.get("host", "?"), [0.0, 0, avail])
        node[0] += est / (1.0 + mem_relax / 100.0)
        node[1] += 1
        node[2] = min(node[2], avail)
    for host, (need, count, avail) in nodes.items():
        if need > avail:
            what = "out of core" if out_of_core else "in core"
            hint = (
                "more nodes"
                if out_of_core
                else f"{OUT_OF_CORE} (MUMPS then needs about "
                f"{max(r.get('est_ooc_mb') or 0 for r in reps):,.0f} MB per rank) or more nodes"
            )
            raise OutOfMemoryError(
                f"MUMPS's analysis says the factorization {what} needs about {need:,.0f} MB "
                f"on {host} ({count} rank(s)) and {avail:,.0f} MB are available: use {hint}",
                param=None if out_of_core else "out_of_core",
            )
