"""Numba compile settings, in one place.

``cache=True`` writes compiled kernels next to the sources (``__pycache__``), so
only the first process on a machine pays the compile time; later runs, test
sessions and Dask workers load the machine code from disk.  ``fastmath`` stays
off: the events of interest are 1e-7 of a bubble's energy and reassociation
would change bits between kernels that must agree.  No ``parallel=True``: the
systems of the paper are small, and one process per run (Dask) is the right
unit of parallelism; serial loops also keep every sum in a fixed order, so
the same seed gives the same bits.
"""
from __future__ import annotations

import numba

NJIT = dict(cache=True, fastmath=False, nogil=True, error_model="numpy")

njit = numba.njit(**NJIT)


def jit(fn):
    """Decorate ``fn`` with the project's numba settings."""
    return numba.njit(**NJIT)(fn)
