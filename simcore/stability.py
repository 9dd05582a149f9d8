"""The largest stable step of each fixed-step scheme, and the guard that keeps a run below it.

One bound, computed one way (docs/numerics.md, "The stability bound"): the
linear stability of the scheme's step for Eq. 3 linearised about the current
packing.  With ``K`` the stiffness matrix of the bulk (the Hessian of E over
the bulk coordinates, walls held) and ``A`` the drag matrix (``I`` for the
mean-field drag, ``beta I + Lap`` for the contact drag), a small displacement
``u`` obeys ``A du/dt = -K u`` and one step maps ``u -> M(h) u``:

``euler``            ``M = I - h A^-1 K``; stable iff ``h lambda_max(K, A) <= 2``
``trapezoid-block``  ``M = I - h B^-1 K``, ``B = I + h/2 D`` (``D``: the
                     ``d x d`` diagonal blocks of ``K``); stable iff
                     ``h lambda_max(K, B(h)) <= 2``, solved for ``h`` by bisection
``trapezoid-jacobi`` ``M = I - h P B^-1 K`` with ``P = sum_{k<=s} G^k``,
                     ``G = -h/2 B^-1 O`` (``O = K - D``, ``s`` sweeps); stable iff
                     every eigenvalue ``mu`` of ``P B^-1 K`` has ``|1 - h mu| <= 1``
``trapezoid``, ``adaptive``, ``rosenbrock``  A-stable: no bound (``inf``)

The guard's limit, the "largest stable step" every message quotes, is the
fraction :data:`FRACTION` of that bound measured on sheared packings (the
stability map, docs/numerics.md): the linear bound holds at zero rate, but
contacts that open and close within a step make the sheared limit lower.

The affine term of the mean-field drag (``d v_x / d y = rate``) is left out:
it is a shear of size ``rate`` against stiffnesses of order one.  Modes with
``lambda <= 0`` (rattlers, floppy modes, a packing at a saddle) are physics,
not numerics, and do not limit the step.

:class:`Guard` applies the bound to a run: before the first step, and again
every :func:`check_every` steps once the neighbour list has been rebuilt (the
bound moves with the contacts).  Between checks the time loop watches for
what a linear bound misses (``simcore.loop``: a growing step-to-step
oscillation of E, or E rising at zero strain rate).
"""
from __future__ import annotations

import math

import numpy as np

from .config import jit_glue
from .forces import forces_and_stiffness
from .settings import BOUNDED_INTEGRATORS as BOUNDED
#: the guarded limit of each scheme as a fraction of its linear bound: below the smallest step at
#: which the stability map saw a sheared packing fail (benchmarks/results/stability_map.csv;
#: docs/numerics.md): nonlinear contact changes within a step, and the moving bound, make the
#: real limit of trapezoid-jacobi fall well below its linear bound at high rates
FRACTION = {"euler": 0.85, "trapezoid-block": 0.85, "trapezoid-jacobi": 0.6}
#: ``--dt auto`` takes this fraction of the guarded limit
SAFETY = 0.9
#: bubble-steps between two checks of the bound (made only when the list was rebuilt since the last one):
#: a check costs about as much as this many bubble-steps of a fixed-step run over a hundred
CHECK_BUBBLE_STEPS = 200_000_000
#: the checks fall on multiples of this many steps
CHECK_GRAIN = 10_000


def check_every(n_bulk: int) -> int:
    """Steps between two checks of the bound for ``n_bulk`` moving bubbles (a multiple of CHECK_GRAIN)."""
    return max(1, CHECK_BUBBLE_STEPS // max(int(n_bulk), 1) // CHECK_GRAIN) * CHECK_GRAIN
#: problems up to this many coordinates are solved densely (LAPACK), larger ones by ARPACK
DENSE_MAX = 700
#: relative width to which the bisections locate the bound
RTOL = 1e-3


class UnstableStepError(ValueError):
    """The requested step is above the scheme's stability bound for this packing (refused before any step)."""

    def __init__(self, integrator, h, bound, where="the equilibrated packing"):
        self.integrator, self.h, self.bound = integrator, h, bound
        super().__init__(
            f"dt = {h:.4g} is above the stability limit of '{integrator}' for {where}: the largest stable step "
            f"is {bound:.4g} tau_d (docs/numerics.md); use a step of {SAFETY * bound:.3g} or less (--dt), or "
            "stability='auto' (--dt auto)")


def bulk_matrices(pos, radius, pi, pj, L, alpha, nb, contact_drag=False, beta=1e-3):
    """``(K, A)``: the bulk stiffness matrix (scipy CSR, ``nb d`` square) and the drag matrix (None for ``I``).

    ``K`` is minus :func:`simcore.forces.jacobian_sparse` at zero rate over the bulk, assembled from the
    pair blocks with array operations.
    """
    import scipy.sparse as sp

    n, d = pos.shape
    f = np.zeros((n, d))
    kb = np.zeros((pi.size, d, d))
    c = np.zeros(pi.size, np.bool_)
    forces_and_stiffness(pos, radius, pi, pj, L, alpha, f, kb, c)
    i, j, blk = pi[c], pj[c], kb[c]
    a = np.arange(d)
    rows, cols, vals = [], [], []
    for p, q, sgn in ((i, i, -1.0), (j, j, -1.0), (i, j, 1.0), (j, i, 1.0)):  # J_ii = +kb, J_ij = -kb; K = -J
        keep = (p < nb) & (q < nb)
        rows.append((p[keep, None, None] * d + a[None, :, None]).repeat(d, axis=2).ravel())
        cols.append((q[keep, None, None] * d + a[None, None, :]).repeat(d, axis=1).ravel())
        vals.append((sgn * blk[keep]).ravel())
    K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nb * d, nb * d))
    K = (0.5 * (K + K.T)).tocsr()
    if not contact_drag:
        return K, None
    deg = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    both = (j < nb) & (i < nb)
    i, j = i[both], j[both]
    lap = sp.coo_matrix((-np.ones(2 * i.size), (np.r_[i, j], np.r_[j, i])), shape=(nb, nb)).tocsr()
    lap = lap + sp.diags(deg[:nb].astype(float) + beta)
    return K, sp.kron(lap, sp.identity(d)).tocsr()


def _diag_blocks(K, d):
    """``D``, the ``d x d`` diagonal blocks of ``K``, as a CSR matrix."""
    import scipy.sparse as sp

    K = K.tocoo()
    keep = (K.row // d) == (K.col // d)
    return sp.csr_matrix((K.data[keep], (K.row[keep], K.col[keep])), shape=K.shape)


def _lam_max(K, B=None):
    """Largest eigenvalue of the symmetric pencil ``K x = lambda B x`` (``B`` SPD; None: identity)."""
    n = K.shape[0]
    if n == 0:
        return 0.0
    if n <= DENSE_MAX:
        import scipy.linalg as sl

        w = sl.eigh(K.toarray(), None if B is None else B.toarray(), eigvals_only=True, subset_by_index=[n - 1, n - 1])
        return float(w[-1])
    import scipy.sparse.linalg as sla

    w = sla.eigsh(K, k=1, M=B, which="LA", tol=1e-8, return_eigenvectors=False)
    return float(w[-1])


def euler_bound(K, A=None):
    """``2 / lambda_max(K, A)`` (inf when no mode is stiff)."""
    lam = _lam_max(K, A)
    return 2.0 / lam if lam > 0 else math.inf


def _bisect(stable, lo, hi_max=1e3):
    """The largest ``h`` with ``stable(h)``, given ``stable(lo)`` (inf when stable up to ``hi_max``)."""
    hi = 2.0 * lo
    while stable(hi):
        lo, hi = hi, 2.0 * hi
        if lo > hi_max:
            return math.inf
    while hi - lo > RTOL * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def _block_floor(D, d):
    """The smallest eigenvalue of the ``d x d`` diagonal blocks of ``D`` (negative for a compressed contact's
    tangential term); ``I + h/2 D`` is positive definite iff ``1 + h/2`` times it is positive."""
    n = D.shape[0]
    if n == 0:
        return 0.0
    blocks = D.toarray().reshape(n // d, d, n // d, d)[np.arange(n // d), :, np.arange(n // d), :] \
        if n <= DENSE_MAX else np.array([D[i:i + d, i:i + d].toarray() for i in range(0, n, d)])
    return float(np.linalg.eigvalsh(blocks).min())


def block_stable(K, D, h, d=2):
    """Whether the co-moving block trapezoid is stable at ``h``: ``I + h/2 D`` positive definite (its block
    solves exist) and ``h lambda_max(K, I + h/2 D) <= 2``."""
    import scipy.sparse as sp

    if 1.0 + 0.5 * h * _block_floor(D, d) <= 0.0:
        return False
    B = sp.identity(K.shape[0], format="csr") + 0.5 * h * D
    return h * _lam_max(K, B) <= 2.0 * (1 + 1e-12)


def jacobi_modes(K, D, h, sweeps):
    """Eigenvalues ``mu`` of ``P B^-1 K`` (all of them when dense; ARPACK's six largest otherwise)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    n = K.shape[0]
    B = (sp.identity(n, format="csc") + 0.5 * h * D).tocsc()
    O = (K - D).tocsr()
    Binv = sla.splu(B)

    def apply(x):  # (P B^-1 K) x
        y = Binv.solve(K @ x)
        acc, g = y.copy(), y
        for _ in range(sweeps):
            g = -0.5 * h * Binv.solve(O @ g)
            acc += g
        return acc

    if n <= DENSE_MAX:
        N = np.column_stack([apply(e) for e in np.eye(n)]) if n else np.zeros((0, 0))
        return np.linalg.eigvals(N)
    op = sla.LinearOperator((n, n), matvec=apply, dtype=float)
    return sla.eigs(op, k=6, which="LM", tol=1e-8, return_eigenvectors=False)


def jacobi_stable(K, D, h, sweeps, d=2):
    """Whether the Jacobi trapezoid with ``sweeps`` corrections is stable at ``h``: ``|1 - h mu| <= 1`` for every
    mode with ``Re mu > 0`` (those with ``Re mu <= 0`` are the packing's own soft or unstable modes)."""
    if 1.0 + 0.5 * h * _block_floor(D, d) <= 0.0:
        return False
    mu = jacobi_modes(K, D, h, sweeps)
    mu = mu[mu.real > 0]
    return bool(np.all(np.abs(1.0 - h * mu) <= 1.0 + 1e-9))


def step_is_stable(integrator, h, K, A=None, sweeps=2, d=2):
    """Whether ``integrator`` at step ``h`` is linearly stable for the packing of ``K`` (and drag ``A``)."""
    if integrator not in BOUNDED:
        return True
    if integrator == "euler":
        return h * _lam_max(K, A) <= 2.0 * (1 + 1e-12)
    D = _diag_blocks(K, d)
    if integrator == "trapezoid-block" or sweeps == 0:
        return block_stable(K, D, h, d)
    return jacobi_stable(K, D, h, sweeps, d)


def largest_stable_step(integrator, K, A=None, sweeps=2, d=2):
    """The largest stable step of ``integrator``: :data:`FRACTION` of :func:`linear_bound` (inf if A-stable)."""
    return FRACTION.get(integrator, 1.0) * linear_bound(integrator, K, A, sweeps, d)


def linear_bound(integrator, K, A=None, sweeps=2, d=2):
    """The linear stability bound of the module docstring for ``integrator`` (inf for the A-stable schemes)."""
    if integrator not in BOUNDED:
        return math.inf
    h_e = euler_bound(K, A)
    if integrator == "euler" or not math.isfinite(h_e):
        return h_e
    return _bisect(lambda h: step_is_stable(integrator, h, K, A, sweeps, d), h_e)


class Guard:
    """The stability bound of one run, its checks and its mode.

    ``mode`` (``IntegratorSettings.stability``): 'check' refuses a step above
    the bound (:class:`UnstableStepError` before any step; a run whose bound
    falls below its step stops with the series kept), 'auto' takes
    ``min(dt, SAFETY * bound)`` and lowers the step when the bound falls;
    'watch' and 'off' check no bound (the time loop's watch runs for 'watch').
    """

    def __init__(self, settings, geometry, d):
        self.settings, self.geometry, self.d = settings, geometry, d
        self.bounded = settings.integrator in BOUNDED
        self.mode = settings.stability if self.bounded and settings.stability in ("check", "auto") else "off"
        self.bound = math.inf if not self.bounded else math.nan  # nan: not computed (a check passed without it)
        self.checked_rebuilds = -1

    def matrices(self, pos, radius, pi, pj):
        g, s = self.geometry, self.settings
        return bulk_matrices(pos, radius, pi, pj, g.L, g.alpha, g.n_bulk, s.drag == "contact", s.beta)

    def bound_of(self, pos, radius, pi, pj):
        """The largest stable step at this packing (computes it; also for mode 'off', for messages)."""
        K, A = self.matrices(pos, radius, pi, pj)
        return largest_stable_step(self.settings.integrator, K, A, self.settings.sweeps, self.d)

    def first_step(self, h, pos, radius, pi, pj):
        """The step to start with: ``h`` (checked), or the guarded one for 'auto'.  'check' verifies ``h``
        with one eigenvalue computation and finds the limit (a bisection) only to quote it when refusing."""
        if self.mode == "off":
            return h
        if self.mode == "check":
            if self.recheck(h, pos, radius, pi, pj) is None:
                raise UnstableStepError(self.settings.integrator, h, self.bound)
            return h
        self.bound = self.bound_of(pos, radius, pi, pj)
        return min(h, SAFETY * self.bound)

    def recheck(self, h, pos, radius, pi, pj):
        """The step after a check: ``h``, a lower one ('auto'), or None when ``h`` is no longer stable."""
        K, A = self.matrices(pos, radius, pi, pj)
        s = self.settings
        if step_is_stable(s.integrator, h / FRACTION[s.integrator], K, A, s.sweeps, self.d):
            return h
        self.bound = largest_stable_step(s.integrator, K, A, s.sweeps, self.d)
        return SAFETY * self.bound if self.mode == "auto" else None


#: a step-to-step oscillation of E is an instability after this many consecutive sign changes of dE
#: whose amplitude has not decayed
OSC_STEPS = 32
#: E rising this many steps in a row at zero strain rate is an instability (overdamped: E only falls)
RISE_STEPS = 8
#: changes of E below this fraction of |E| are round-off and neither start nor continue a window
NOISE = 1e-11


@jit_glue
def unstable(st, prm, e):
    """The in-run detector of the time loop: whether the step at ``st`` shows a numerical instability.

    Called once per step before the recorder (``st[0].prev_energy`` is E one
    step back).  A re-entry at the same step (a chunk boundary) is skipped, so
    the verdict does not depend on how a run is chunked.  Two signatures of a
    step above the stability limit that a bound at one packing can miss:
    ``OSC_STEPS`` sign changes of dE in a row with an amplitude that has not
    decayed (the first-order term of an alternating mode; a stable mode near
    the limit alternates too but decays), and, at zero strain rate,
    ``RISE_STEPS`` rises of E in a row.  ``osc_start``/``rise_start`` hold the
    step where the window began: what was recorded before it is sound.
    """
    s = st[0]
    if s.have_prev == 0 or s.prev_t == s.t:
        return False
    de = e - s.prev_energy
    floor = NOISE * abs(e)
    if abs(de) <= floor:
        s.osc_count = 0
        s.rise_count = 0
        s.prev_de = de
        return False
    if s.prev_de * de < 0.0 and abs(s.prev_de) > floor:
        if s.osc_count == 0:
            s.osc_start = s.step - 1
            s.osc_amp = abs(s.prev_de)
        s.osc_count += 1
    else:
        s.osc_count = 0
    if prm.rate == 0.0 and de > 0.0:
        if s.rise_count == 0:
            s.rise_start = s.step - 1
        s.rise_count += 1
    else:
        s.rise_count = 0
    s.prev_de = de
    return (s.osc_count >= OSC_STEPS and abs(de) >= s.osc_amp) or s.rise_count >= RISE_STEPS
