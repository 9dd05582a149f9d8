"""Coordination number Z of bulk bubbles, with and without rattlers.

A rattler is a bulk bubble with fewer than ``d + 1`` contacts: it cannot be in
stable mechanical equilibrium (in d dimensions a bubble needs at least d + 1
repulsive contacts not all in one half-space).  Removing one can drop a
neighbour below the threshold, so removal is iterated to a fixed point (the
usual "rattler pruning" of jamming studies).  Wall bubbles are never removed
and count as contacts of the bulk bubbles they touch; wall-wall contacts do
not enter Z, which is a mean over bulk bubbles (docs/model.md "Observables").
"""
from __future__ import annotations

import numpy as np

from simcore.config import jit

from simcore.cells import contact_pairs

from . import _pebble, plotting
from .network import _validate, bond_arrays, configuration


@jit
def rattler_mask(n, pi, pj, role, z_min):
    """Iteratively prune bulk bubbles with fewer than ``z_min`` contacts.

    Parameters
    ----------
    n : int
    pi, pj : (m,) int64
        Contacts.
    role : (n,) int8
        Only ``role == 0`` bubbles can be rattlers.
    z_min : int
        ``d + 1`` for the usual definition.

    Returns
    -------
    rattler : (n,) bool
    deg : (n,) int64
        Contacts among non-rattlers (after pruning).
    """
    indptr, nbr, _ = _pebble._csr(n, pi, pj)
    deg = np.empty(n, np.int64)
    for i in range(n):
        deg[i] = indptr[i + 1] - indptr[i]
    rattler = np.zeros(n, np.bool_)
    queued = np.zeros(n, np.bool_)
    queue = np.empty(n, np.int64)
    tail = 0
    for i in range(n):
        if role[i] == 0 and deg[i] < z_min:
            queue[tail] = i
            tail += 1
            queued[i] = True
    head = 0
    while head < tail:
        i = queue[head]
        head += 1
        rattler[i] = True
        for k in range(indptr[i], indptr[i + 1]):
            j = nbr[k]
            if rattler[j]:
                continue
            deg[j] -= 1
            if role[j] == 0 and deg[j] < z_min and not queued[j]:
                queue[tail] = j
                tail += 1
                queued[j] = True
        deg[i] = 0
    return rattler, deg


class Coordination:
    """Mean coordination of bulk bubbles, with and without rattlers.

    Parameters
    ----------
    z_min : int or None
        Contacts below which a bulk bubble is a rattler; None gives ``d + 1``.

    Attributes (after :meth:`compute`)
    ----------------------------------
    Z : float
        ``Z = (1 / N_bulk) sum_{i bulk} z_i``, ``z_i`` all contacts of i (walls included).
    Z_nr : float
        Same over non-rattler bulk bubbles, counting contacts with non-rattlers only.
    rattler_fraction : float
        Rattlers over bulk bubbles.
    """

    def __init__(self, z_min: int | None = None):
        if z_min is not None and (int(z_min) != z_min or z_min < 1):
            raise ValueError(f"z_min must be a positive integer or None, got {z_min!r}")
        self.z_min = z_min
        self._done = False

    def compute(self, pos, radius: np.ndarray | None = None, role: np.ndarray | None = None,
                L: float | None = None) -> "Coordination":
        """Contacts from ``simcore.cells.contact_pairs``, then :meth:`compute_bonds`.

        Parameters
        ----------
        pos : (n, d) float64, or a configuration object given alone
            (``avalanche.Run(...).frame(k)``; :func:`analysis.network.configuration`)
        radius : (n,) float64
        role : (n,) int8
        L : float
        """
        pos, radius, role, L, _ = configuration(pos, radius, role, L)
        pos, radius, role = _validate(pos, radius, role)
        pi, pj, _ = contact_pairs(pos, radius, float(L))
        return self.compute_bonds(pi, pj, role, dim=pos.shape[1])

    def compute_bonds(self, pi: np.ndarray, pj: np.ndarray, role: np.ndarray, dim: int = 2) -> "Coordination":
        """Coordination from a contact list.

        Parameters
        ----------
        pi, pj : (m,) int
        role : (n,) int
        dim : int
            Space dimension (sets ``z_min = dim + 1`` by default).
        """
        role = np.ascontiguousarray(role, dtype=np.int8)
        n = role.size
        pi, pj = bond_arrays(n, pi, pj)
        z_min = dim + 1 if self.z_min is None else int(self.z_min)
        bulk = role == 0
        z = np.bincount(pi, minlength=n) + np.bincount(pj, minlength=n)
        rattler, deg = rattler_mask(n, pi, pj, role, z_min)
        self._z = z
        self._bulk = bulk
        self._rattler = rattler
        self._deg = deg
        nb = int(bulk.sum())
        keep = bulk & ~rattler
        self._Z = float(z[bulk].mean()) if nb else float("nan")
        self._Z_nr = float(deg[keep].mean()) if keep.any() else 0.0
        self._frac = float(rattler.sum() / nb) if nb else float("nan")
        self._done = True
        return self

    def _need(self):
        if not self._done:
            raise RuntimeError("call compute(...) first")

    @property
    def Z(self) -> float:
        """Mean contacts per bulk bubble, rattlers included."""
        self._need()
        return self._Z

    @property
    def Z_nr(self) -> float:
        """Mean contacts per non-rattler bulk bubble, among non-rattlers (0 if all rattle)."""
        self._need()
        return self._Z_nr

    @property
    def rattler_fraction(self) -> float:
        self._need()
        return self._frac

    @property
    def rattlers(self) -> np.ndarray:
        """(n,) bool: rattler bubbles (always False on walls)."""
        self._need()
        return self._rattler

    @property
    def contacts(self) -> np.ndarray:
        """(n,) int64: contacts of each bubble, before pruning."""
        self._need()
        return self._z

    def plot(self, ax=None, bins=None):
        """Histogram of contacts per bulk bubble, rattlers hatched (``plotting.plot_contact_histogram``)."""
        self._need()
        return plotting.plot_contact_histogram(self._z, self._bulk, self._rattler, ax=ax, bins=bins)
