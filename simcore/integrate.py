"""Time integration of Eq. 3, with the whole time loop inside numba.

Equation of motion (b = 1): ``A v = F + beta v_aff + w`` over the bulk bubbles,
with ``v_aff = rate (y - H/2) x_hat`` the imposed affine flow and the walls
moving rigidly at ``+-rate H / 2`` (prescribed).  The drag closures differ in
``A`` and ``beta`` (MODEL.md "Equation of motion"):

``mean-field`` (the paper's):  ``A = I``, ``beta = 1``, ``w = 0``: ``v = F + v_aff``.
``contact``:  ``A = beta I + Lap``, where ``Lap`` is the graph Laplacian of the
    contacts (``(Lap v)_i = sum_{j in contacts} (v_i - v_j)``, wall partners
    entering through ``w_i = sum_{wall j} v_j``).  That is the *unnormalised*
    form ``b sum_j (v_i - v_j) = F_i`` plus a small background drag
    ``beta (v_i - v_aff)``: exactly the 1-D chain of paper Eq. 4 with
    ``beta1 = b`` and ``beta2 = beta b`` (default ``beta = 1e-3``; 0 is allowed
    when every cluster touches a wall).  The unnormalised form was chosen over
    ``v_i - <v_j> = F_i`` because its right-hand side sums to zero over any
    cluster (Newton's third law), so the linear system stays consistent for
    floating clusters, and its matrix is symmetric.  A bubble without
    contacts falls back to the mean-field background (``v = v_aff``).

Integrators (``h`` fixed unless adaptive):

``euler``            ``dr = h v``
``trapezoid-block``  paper's semi-implicit trapezoid with the per-bubble d x d
                     diagonal blocks of ``J``, in the co-moving frame: ``dr = a + du``
                     with ``a = h rate (y - H/2) x_hat`` the affine displacement and
                     ``(I - h/2 J_ii) du_i = h F_i + h/2 sum_j K_ij (a_i - a_j)``
                     (mean-field only).  Applying the diagonal blocks to the full
                     displacement instead would damp each bubble's affine advection
                     against neighbours that in truth move along (measured: 11 %
                     stress error at h = 0.1, rate 1e-3; benchmarks/bench_accuracy.py).
``trapezoid-jacobi`` the block solve followed by ``sweeps`` block-Jacobi
                     corrections towards the full system (2-D mean-field): second
                     order at a fraction of the cost of the sparse solve
``trapezoid``        the same with the full sparse ``J``, solved by conjugate
                     gradients (block-Jacobi preconditioner, warm start from the
                     previous step):  ``(A - h/2 J) dr = h (F + beta v_aff + w) + h/2 c``
``adaptive``         the full trapezoid step with the embedded explicit-Euler
                     estimate ``err = |dr - h v|`` (a linearly implicit 2(1)
                     pair); the user sets ``tol`` (length units, max-norm per
                     bubble), the step follows ``h *= clip(0.9 (tol/err)**0.5, 0.2, 5)``.

``J`` is the Jacobian of the forces over bulk bubbles; ``c_i = h_w``-terms
``sum_{wall j} (-K_ij) dr_j / h`` carry the prescribed wall motion across the
step.  The affine term's ``d v_x / d y = beta rate`` enters with the previous
step's ``dr_y`` (lagged, a third-order local term at the shear rates used).
"""
from __future__ import annotations

import numpy as np

from .cells import build_pairs, min_image, rebuild_due, rebuild_threshold2, wrap
from .config import jit
from .forces import forces_and_stiffness
from .bubblepass import bubble_step, fixed_images_valid, group_lag, jacobi_step, jacobi_tables, neighbour_groups
from .pairpass import (MAX_RELATIVE_OVERLAP, STEP_AFFINE, STEP_BLOCK, STEP_EULER, aligned_rows, block_rows,
                       jacobi_rows, pair_rows, pull_rows, pull_structure, step_move)

EULER, TRAP_BLOCK, TRAP_FULL, ADAPTIVE, TRAP_JACOBI = 0, 1, 2, 3, 4
INTEGRATORS = {"euler": EULER, "trapezoid-block": TRAP_BLOCK, "trapezoid": TRAP_FULL, "adaptive": ADAPTIVE,
               "trapezoid-jacobi": TRAP_JACOBI}
MEAN_FIELD, CONTACT = 0, 1
CLOSURES = {"mean-field": MEAN_FIELD, "contact": CONTACT}

# status codes of run_chunk
RUNNING, DONE, BUFFER_FULL, BLOWUP, SOLVER_FAILED = 0, 1, 2, 3, 4

# blow-up bound (an overlap beyond this fraction of R_i + R_j is not a foam any more): pairpass.MAX_RELATIVE_OVERLAP

# layout of the float parameter vector
FP_L, FP_H, FP_ALPHA, FP_SKIN, FP_RATE, FP_BETA, FP_H0, FP_TOL, FP_HMAX, FP_TEND, FP_EWALL, FP_CGTOL = range(12)
N_FP = 12
# integer parameter vector
IP_NBULK, IP_NWALL, IP_CLOSURE, IP_INTEG, IP_STEP_END, IP_STRIDE, IP_FRAME_EVERY, IP_CGMAX, IP_FINAL, IP_EXTREMA, \
    IP_SWEEPS, IP_KERNEL = range(12)
N_IP = 12
#: ``IntegratorSettings.kernel``; ``ip[IP_KERNEL]`` holds 0 (the vector passes: pairpass.py, bubblepass.py)
#: or 1 (the scalar pass)
KERNELS = ("auto", "vector", "scalar")
#: the integrators with a vector pass (2-D, mean-field, alpha = 2); 'auto' takes it for them at every size:
#: measured faster than the scalar pass from N = 6 to N = 300 (benchmarks/results/step.csv)
VECTOR_INTEGRATORS = ("euler", "trapezoid-block", "trapezoid-jacobi")
#: from this many bubbles on, the vector path takes the group kernels of bubblepass.py (each pair
#: evaluated from both sides, no row buffer, no pull), whose cost per bubble grows little with N:
#: bubble_step for 'euler' and 'trapezoid-block', jacobi_step (start, sweeps and move, pipelined) for
#: 'trapezoid-jacobi'.  With their fused multiply-adds and per-list periodic images they are faster than
#: the pair rows and pull of pairpass.py at every size for all three steps (N = 30, whole steps: the
#: block trapezoid 16 against 18 ns per bubble-step, the Jacobi one 25-30 against 35; docs/performance.md),
#: from 64 bubbles (N = 8) on; below, a step's fixed costs (the group kernels' scalar remainder, the
#: wall groups' stored sums) outweigh their arithmetic: at N = 6 the pair rows take 1.0 / 1.06 / 1.40 us
#: per step against 1.28 / 1.40 / 1.70 (euler, block, Jacobi); at N = 8-10 the two are within the
#: machine's noise for euler and block and the group kernels 10-15 % faster for Jacobi; from N = 12 the
#: group kernels are faster for all three.  pairpass.py's pass also takes the systems too narrow for fixed images
#: (bubblepass.fixed_images_valid: about 4 x 4 bubbles and below) and is the tests' second implementation.
GROUP_MIN_BUBBLES = {"euler": 64, "trapezoid-block": 64, "trapezoid-jacobi": 64}
GROUP_MIN_EULER, GROUP_MIN_BLOCK, GROUP_MIN_JACOBI = (GROUP_MIN_BUBBLES["euler"], GROUP_MIN_BUBBLES["trapezoid-block"],
                                                      GROUP_MIN_BUBBLES["trapezoid-jacobi"])
# float state vector: time, strain, step size, the previous sample (t, strain, E, sigma, P), strain at the last build
FS_T, FS_STRAIN, FS_H, FS_PT, FS_PSTRAIN, FS_E, FS_SIG, FS_P, FS_SREF = range(9)
N_FS = 9
# int state vector: step, rebuilds, last emitted step, dirE, dirS, have_prev, grid index, rejected steps, CG iterations
IS_STEP, IS_REBUILDS, IS_LAST, IS_DIRE, IS_DIRS, IS_PREV, IS_GRID, IS_REJECT, IS_CGIT, IS_LASTFRAME, IS_DROPS = range(11)
N_IS = 11


@jit
def _solve_small(M, b, x):
    """x = M^-1 b for a 2x2 or 3x3 block (Cramer's rule)."""
    d = b.size
    if d == 2:
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
        x[0] = (M[1, 1] * b[0] - M[0, 1] * b[1]) / det
        x[1] = (M[0, 0] * b[1] - M[1, 0] * b[0]) / det
        return
    c00 = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    c01 = M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]
    c02 = M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]
    det = M[0, 0] * c00 + M[0, 1] * c01 + M[0, 2] * c02
    c10 = M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]
    c11 = M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]
    c12 = M[0, 1] * M[2, 0] - M[0, 0] * M[2, 1]
    c20 = M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]
    c21 = M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]
    c22 = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    x[0] = (c00 * b[0] + c10 * b[1] + c20 * b[2]) / det
    x[1] = (c01 * b[0] + c11 * b[1] + c21 * b[2]) / det
    x[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det


@jit
def _matvec(x, y, pi, pj, kb, contact, nb, beta, lap, hh):
    """y = (beta I + lap * Lap - hh * J) x over the bulk unknowns (walls held at 0)."""
    d = x.shape[1]
    for i in range(nb):
        for a in range(d):
            y[i, a] = beta * x[i, a]
    for k in range(pi.size):
        if not contact[k]:
            continue
        i, j = pi[k], pj[k]
        jb = j < nb
        for a in range(d):
            xj = x[j, a] if jb else 0.0
            s = 0.0
            for b in range(d):
                xjb = x[j, b] if jb else 0.0
                s += kb[k, a, b] * (x[i, b] - xjb)
            t = lap * (x[i, a] - xj) - hh * s
            y[i, a] += t
            if jb:
                y[j, a] -= t


@jit
def _precond(pi, pj, kb, contact, nb, beta, lap, hh, pinv):
    """Block-Jacobi preconditioner: inverse diagonal blocks of the CG matrix."""
    d = kb.shape[1]
    blocks = np.zeros((nb, d, d))
    for i in range(nb):
        for a in range(d):
            blocks[i, a, a] = beta
    for k in range(pi.size):
        if not contact[k]:
            continue
        i, j = pi[k], pj[k]
        for a in range(d):
            blocks[i, a, a] += lap
            for b in range(d):
                blocks[i, a, b] -= hh * kb[k, a, b]
        if j < nb:
            for a in range(d):
                blocks[j, a, a] += lap
                for b in range(d):
                    blocks[j, a, b] -= hh * kb[k, a, b]
    e = np.zeros(d)
    col = np.zeros(d)
    for i in range(nb):
        if blocks[i, 0, 0] == 0.0:  # a rattler in the contact closure with beta = 0
            for a in range(d):
                blocks[i, a, a] = 1.0
        for b in range(d):
            e[:] = 0.0
            e[b] = 1.0
            _solve_small(blocks[i], e, col)
            for a in range(d):
                pinv[i, a, b] = col[a]


@jit
def cg_solve(x, rhs, pi, pj, kb, contact, nb, beta, lap, hh, rtol, maxit):
    """Preconditioned CG for ``(beta I + lap Lap - hh J) x = rhs`` (bulk rows); x is the warm start.

    Returns the iteration count, or -1 if it did not converge.
    """
    d = x.shape[1]
    pinv = np.empty((nb, d, d))
    _precond(pi, pj, kb, contact, nb, beta, lap, hh, pinv)
    n = x.shape[0]
    r = np.zeros((n, d))
    z = np.zeros((n, d))
    p = np.zeros((n, d))
    q = np.zeros((n, d))
    _matvec(x, q, pi, pj, kb, contact, nb, beta, lap, hh)
    bnorm = 0.0
    rz = 0.0
    for i in range(nb):
        for a in range(d):
            r[i, a] = rhs[i, a] - q[i, a]
            bnorm += rhs[i, a] * rhs[i, a]
    if bnorm == 0.0:
        bnorm = 1.0
    for i in range(nb):
        for a in range(d):
            s = 0.0
            for b in range(d):
                s += pinv[i, a, b] * r[i, b]
            z[i, a] = s
            p[i, a] = s
            rz += r[i, a] * s
    for it in range(maxit + 1):
        rr = 0.0
        for i in range(nb):
            for a in range(d):
                rr += r[i, a] * r[i, a]
        if rr <= rtol * rtol * bnorm:
            return it
        if it == maxit:
            break
        _matvec(p, q, pi, pj, kb, contact, nb, beta, lap, hh)
        pq = 0.0
        for i in range(nb):
            for a in range(d):
                pq += p[i, a] * q[i, a]
        if pq == 0.0:
            return -1
        al = rz / pq
        rz_new = 0.0
        for i in range(nb):
            for a in range(d):
                x[i, a] += al * p[i, a]
                r[i, a] -= al * q[i, a]
        for i in range(nb):
            for a in range(d):
                s = 0.0
                for b in range(d):
                    s += pinv[i, a, b] * r[i, b]
                z[i, a] = s
                rz_new += r[i, a] * s
        be = rz_new / rz
        rz = rz_new
        for i in range(nb):
            for a in range(d):
                p[i, a] = z[i, a] + be * p[i, a]
    return -1


@jit
def _emit(step, t, strain, e, sig, P, rec_step, rec_val, m):
    rec_step[m] = step
    rec_val[m, 0] = t
    rec_val[m, 1] = strain
    rec_val[m, 2] = e
    rec_val[m, 3] = sig
    rec_val[m, 4] = P
    return m + 1


@jit
def wall_observables(f, nb, nw):
    """Shear stress and pressure per wall bubble from the forces on the walls."""
    n = f.shape[0]
    sig = 0.0
    P = 0.0
    for i in range(nb, nb + nw):
        sig += f[i, 0]
        P -= f[i, 1]
    for i in range(nb + nw, n):
        sig -= f[i, 0]
        P += f[i, 1]
    if nw == 0:
        return 0.0, 0.0
    return sig / (2 * nw), P / (2 * nw)


@jit
def _velocities(pos, f, pi, pj, kb, contact, vel, nb, H, rate, bet, lap, vw_top, cgtol, cgmax, rhs):
    """Bulk velocities at the current positions (Eq. 3); returns CG iterations (0 for mean-field)."""
    n, d = pos.shape
    for i in range(nb, n):
        for a in range(d):
            vel[i, a] = 0.0
        vel[i, 0] = -vw_top if i < n - (n - nb) // 2 else vw_top
    if lap == 0.0:
        for i in range(nb):
            for a in range(d):
                vel[i, a] = f[i, a]
            vel[i, 0] += rate * (pos[i, 1] - 0.5 * H)
        return 0
    for i in range(nb):
        for a in range(d):
            rhs[i, a] = f[i, a]
        rhs[i, 0] += bet * rate * (pos[i, 1] - 0.5 * H)
    for k in range(pi.size):
        if contact[k] and pj[k] >= nb:
            for a in range(d):
                rhs[pi[k], a] += vel[pj[k], a]
    return cg_solve(vel, rhs, pi, pj, kb, contact, nb, bet, lap, 0.0, cgtol, cgmax)


@jit
def inverse_contact_distance(radius, pi, pj):
    """``1 / (R_i + R_j)`` for every listed pair (computed once per rebuild)."""
    out = np.empty(pi.size)
    for k in range(pi.size):
        out[k] = 1.0 / (radius[pi[k]] + radius[pj[k]])
    return out


@jit
def mf_pass_2d(pos, radius, sinv, pi, pj, L, alpha, nb, nw, want_blocks, hr, f, bxx, bxy, byy, cx, cy,
               store, kp):
    """Fused 2-D pass for the mean-field explicit and block schemes.

    One sweep over the list gives the forces (into ``f``), the energy, the
    largest relative overlap and, with ``want_blocks``, the symmetric diagonal
    blocks ``dF_i/dr_i = [[bxx, bxy], [bxy, byy]]`` of the bulk bubbles and the
    co-moving terms ``c_i = sum_j K_ij (a_i - a_j)``, where ``a = hr (y - H/2) x_hat``
    is the affine displacement over the step (``hr = h * rate``); walls move
    exactly affinely, so this also carries the prescribed wall motion.  With
    ``store`` the pair blocks go to ``kp`` (3, m): kxx, kxy, kyy (zero for
    pairs not in contact), for the Jacobi sweeps of 'trapezoid-jacobi'.  Scalar code
    with one square root and one division per contact (``sinv = 1/S`` is kept
    per pair): the ``kernel='scalar'`` pass, and the one for alpha != 2 and
    for large systems under ``'auto'``; ``pairpass`` holds the vector pass.
    """
    n = pos.shape[0]
    for i in range(n):
        f[i, 0] = 0.0
        f[i, 1] = 0.0
    if want_blocks:
        for i in range(nb):
            bxx[i] = 0.0
            bxy[i] = 0.0
            byy[i] = 0.0
            cx[i] = 0.0
            cy[i] = 0.0
    e = 0.0
    worst = 0.0
    harmonic = alpha == 2.0
    for k in range(pi.size):
        i = pi[k]
        j = pj[k]
        dx = min_image(pos[i, 0] - pos[j, 0], L)
        dy = pos[i, 1] - pos[j, 1]
        S = radius[i] + radius[j]
        r2 = dx * dx + dy * dy
        if r2 >= S * S:
            if store:
                kp[0, k] = 0.0
                kp[1, k] = 0.0
                kp[2, k] = 0.0
            continue
        ir = 1.0 / np.sqrt(r2)
        iS = sinv[k]
        xi = S - r2 * ir
        q = xi * iS
        if harmonic:
            e += 0.5 * xi * q
            g = ir - iS
        else:
            p = q ** (alpha - 1.0)
            e += S * p * q / alpha
            g = p * ir
        if q > worst:
            worst = q
        fx = g * dx
        fy = g * dy
        f[i, 0] += fx
        f[i, 1] += fy
        f[j, 0] -= fx
        f[j, 1] -= fy
        if want_blocks:
            if harmonic:
                c = ir * ir * ir
            else:
                c = (g + (alpha - 1.0) * iS * q ** (alpha - 2.0)) * ir * ir
            kxx = g - c * dx * dx
            kxy = -c * dx * dy
            kyy = g - c * dy * dy
            if store:
                kp[0, k] = kxx
                kp[1, k] = kxy
                kp[2, k] = kyy
            # K_ij times the relative affine displacement h rate (y_i - y_j) x_hat
            a = hr * dy
            if i < nb:  # always, for a list built with the roles (no wall-wall pairs)
                bxx[i] += kxx
                bxy[i] += kxy
                byy[i] += kyy
                cx[i] += kxx * a
                cy[i] += kxy * a
            if j < nb:
                bxx[j] += kxx
                bxy[j] += kxy
                byy[j] += kyy
                cx[j] -= kxx * a
                cy[j] -= kxy * a
    return e, worst


@jit
def _jacobi_sweep(pi, pj, kp, nb, hh, rate, h, f, cx, cy, bxx, bxy, byy, du, tmp):
    """One block-Jacobi correction of the full trapezoid system (I - h/2 J) du = b.

    ``J du = D du - O du`` with ``(O du)_i = sum_{bulk j} K_ij du_j``; the
    update solves ``(I - h/2 D_i) du_i' = b_i - h/2 (O du)_i``.  Each sweep
    multiplies the error of the block solution by about ``h/2 |O| / (1 + h/2 |D|)``,
    so one sweep makes the scheme second order (the block solve alone is first).
    """
    for i in range(nb):
        tmp[i, 0] = 0.0
        tmp[i, 1] = 0.0
    for k in range(pi.size):
        j = pj[k]
        if j >= nb or kp[0, k] == 0.0 and kp[1, k] == 0.0 and kp[2, k] == 0.0:
            continue
        i = pi[k]
        kxx, kxy, kyy = kp[0, k], kp[1, k], kp[2, k]
        tmp[i, 0] += kxx * du[j, 0] + kxy * du[j, 1]
        tmp[i, 1] += kxy * du[j, 0] + kyy * du[j, 1]
        tmp[j, 0] += kxx * du[i, 0] + kxy * du[i, 1]
        tmp[j, 1] += kxy * du[i, 0] + kyy * du[i, 1]
    for i in range(nb):
        m00 = 1.0 - hh * bxx[i]
        m01 = -hh * (bxy[i] + rate)
        m10 = -hh * bxy[i]
        m11 = 1.0 - hh * byy[i]
        b0 = h * f[i, 0] + hh * cx[i] - hh * tmp[i, 0]
        b1 = h * f[i, 1] + hh * cy[i] - hh * tmp[i, 1]
        det = m00 * m11 - m01 * m10
        du[i, 0] = (m11 * b0 - m01 * b1) / det
        du[i, 1] = (m00 * b1 - m10 * b0) / det


@jit
def run_chunk(pos, image, ref, radius, group, pi, pj, vel, drprev, fp, ip, fs, istate,
              grid, rec_step, rec_val, frame_step, frame_time, frames, counts):
    """Advance the system until the step budget, the end time or a full buffer.

    Parameters (arrays are updated in place; state survives across chunks)
    -----------------------------------------------------------------------
    pos, image, ref : (n, d) positions (periodic axes wrapped at rebuilds), images, list reference
    radius : (n,)
    group : (n,) int8 roles, used to leave the frozen wall-internal springs out of the list
    pi, pj : Verlet list (returned, possibly rebuilt)
    vel : (n, d) velocities of the last step (warm start of the contact solve)
    drprev : (n, d) last step's displacement (warm start and lagged affine term of the sparse solves;
        the vector path, which has neither, does not keep it)
    fp, ip : float / int parameters (``FP_*`` and ``IP_*`` layouts)
    fs, istate : float / int state (``FS_*``, ``IS_*``)
    grid : (g,) sorted times at which a sample is forced (log grids), may be empty
    rec_step (M,), rec_val (M, 5) : samples of t, strain, E, sigma, P
    frame_step (F,), frame_time (F,), frames (F, n, d) : unwrapped positions
    counts : (2,) int64, samples and frames written so far in the buffers

    Recording rule: a step is written when it is a strict local extremum of E
    or of sigma (equal neighbours do not change the direction), a multiple of
    ``stride``, the first step, the first step at or after each ``grid`` time,
    or the last step of the run (reaching ``t_end``, or the step budget when
    ``ip[IP_FINAL]`` is set; any other chunk boundary writes nothing, so the
    record does not depend on how the run was chunked).  So every extremum of the full-resolution series is kept.

    Returns
    -------
    status, pi, pj
        ``DONE``, ``BUFFER_FULL`` (flush and call again), ``BLOWUP`` or
        ``SOLVER_FAILED``; the state is that of the step that failed, not yet advanced.
    """
    n, d = pos.shape
    L, H, alpha, skin = fp[FP_L], fp[FP_H], fp[FP_ALPHA], fp[FP_SKIN]
    rate, beta, tol, hmax = fp[FP_RATE], fp[FP_BETA], fp[FP_TOL], fp[FP_HMAX]
    t_end, e_wall, cgtol = fp[FP_TEND], fp[FP_EWALL], fp[FP_CGTOL]
    nb, nw, closure, integ = ip[IP_NBULK], ip[IP_NWALL], ip[IP_CLOSURE], ip[IP_INTEG]
    step_end, stride, frame_every, cgmax = ip[IP_STEP_END], ip[IP_STRIDE], ip[IP_FRAME_EVERY], ip[IP_CGMAX]
    final = ip[IP_FINAL] != 0
    extrema = ip[IP_EXTREMA] != 0
    lap = 1.0 if closure == CONTACT else 0.0
    bet = beta if closure == CONTACT else 1.0
    M = rec_step.size
    F = frame_step.size
    m = counts[0]
    nf = counts[1]
    vw_top = 0.5 * rate * H
    rmax = 0.0
    for i in range(n):
        rmax = max(rmax, radius[i])
    ycut = 2.0 * rmax + skin
    sweeps = ip[IP_SWEEPS] if integ == TRAP_JACOBI else 0
    if integ == TRAP_JACOBI:
        integ = TRAP_BLOCK  # the same block solve, followed by `sweeps` Jacobi corrections
    fused = d == 2 and closure == MEAN_FIELD and (integ == EULER or integ == TRAP_BLOCK)
    # the harmonic 2-D mean-field pass in vector lanes (pairpass.py); other alpha keep the scalar pass
    fast = fused and alpha == 2.0 and ip[IP_KERNEL] == 0
    # the scalar paths' work arrays, empty on the vector path (a chunk allocates only what its path uses)
    ns = 0 if fast else n
    mp = 0 if fast else pi.size
    nbs = 0 if fast else nb
    f = np.zeros((ns, d))
    kb = np.zeros((mp, d, d))
    contact = np.zeros(mp, np.bool_)
    rhs = np.zeros((ns, d))
    dr = np.zeros((ns, d))
    Mi = np.zeros((d, d))
    bi = np.zeros(d)
    xs = np.zeros(d)
    blocks = np.zeros((nbs, d, d))
    sinv = inverse_contact_distance(radius, pi[:mp], pj[:mp])
    # the vector path's tables: those of the group kernels (bubblepass.neighbour_groups) where
    # GROUP_MIN_BUBBLES and the box allow, else those of the split pass (pairpass.pull_structure);
    # empty ones for the path not taken
    nf8 = n if fast else 0
    # (their fixed periodic images need a box wider than about four list cutoffs: not the tiniest systems)
    images = fixed_images_valid(L, rmax, skin)
    grouped = fast and images and sweeps == 0 and n >= (GROUP_MIN_EULER if integ == EULER else GROUP_MIN_BLOCK)
    jgrouped = fast and images and sweeps > 0 and n >= GROUP_MIN_JACOBI
    groups = grouped or jgrouped
    npull = pi.size if fast and not groups else 0
    S, iS, pi8, pj8, rowptr, jptr, jq, trows = pull_structure(pi[:npull], pj[:npull], radius, nf8)
    ngr = pi.size if groups else 0
    ngn = n if groups else 0
    goff, gnbr, gS, giS, gX, gperm = neighbour_groups(pi[:ngr], pj[:ngr], radius, ngn, min(nb, ngn), pos, L)
    gK, gq = jacobi_tables(goff if jgrouped else goff[:2])
    glag = group_lag(goff, gnbr, gperm, nb) if jgrouped else 0
    elanes = np.zeros(8)
    gcounts = np.zeros(3, np.int64)
    acc = aligned_rows(nf8)
    eout = np.zeros(1)
    kp = np.zeros((3, mp))
    du = np.zeros((n, 2))  # rows for the walls stay zero (jacobi_rows reads them)
    bxx = np.zeros(nbs)
    bxy = np.zeros(nbs)
    byy = np.zeros(nbs)
    cx = np.zeros(nbs)
    cy = np.zeros(nbs)
    minv = np.zeros((nb if fast and not groups else 0, 4))
    du2 = np.zeros((nf8, 2))
    # the vector path's second position buffer (swapped with pos at each step; see the end)
    posb = np.empty((nf8, d))
    flips = 0
    due = -1  # rebuild verdict for this step: -1 unknown (test it), 0 no, 1 yes
    nfin, far, dgam1, thr2 = 0, 0, 0.0, 0.0  # the step's verdicts (the group kernels set them with the forces)
    status = RUNNING
    while True:
        if m >= M - 3 or (frame_every > 0 and nf >= F):
            status = BUFFER_FULL
            break
        step = istate[IS_STEP]
        t = fs[FS_T]
        strain = fs[FS_STRAIN]
        # --- neighbour list, valid at every force evaluation (co-moving half-skin rule, cells.py)
        dgam = strain - fs[FS_SREF]
        if due < 0:
            due = 1 if rebuild_due(pos, ref, dgam, H, skin, ycut) else 0
        if due == 1:
            fs[FS_SREF] = strain
            wrap(pos, image, L)
            pi, pj = build_pairs(pos, radius, L, skin, group)
            ref[:] = pos
            istate[IS_REBUILDS] += 1
            if groups:
                goff, gnbr, gS, giS, gX, gperm = neighbour_groups(pi, pj, radius, n, nb, pos, L)
                if jgrouped:
                    gK, gq = jacobi_tables(goff)
                    glag = group_lag(goff, gnbr, gperm, nb)
            elif fast:
                S, iS, pi8, pj8, rowptr, jptr, jq, trows = pull_structure(pi, pj, radius, n)
            else:
                sinv = inverse_contact_distance(radius, pi, pj)
        if not fast and kb.shape[0] != pi.size:
            kb = np.zeros((pi.size, d, d))
            contact = np.zeros(pi.size, np.bool_)
        # --- forces, energy and wall stresses at t
        h = fs[FS_H]
        clipped = t + h > t_end
        if clipped:
            h = t_end - t
        kind = STEP_EULER if integ == EULER else STEP_BLOCK
        if fast:  # the rebuild test of the step about to be taken (at its end: strain + rate h)
            dgam1 = strain + rate * h - fs[FS_SREF]
            thr2 = rebuild_threshold2(dgam1, skin, ycut)
        if grouped:  # forces, energy and the step itself, into posb (swapped in below, if all is well)
            nbad, nfin, far = bubble_step(kind, pos, goff, gnbr, gS, giS, gX, gperm, L, rate * h, acc, eout, ref,
                                          posb, nb, nw, h, rate, H, vw_top * h, dgam1, thr2, elanes, gcounts)
            e = eout[0]
            worst = 1.0 if nbad > 0 else 0.0
        elif jgrouped:  # the whole step, pipelined: forces, energy, block solve, sweeps, move into posb
            nbad, nfin, far = jacobi_step(pos, goff, gnbr, gS, giS, gX, gperm, L, rate * h, acc, eout, gK, gq, du, du2,
                                          ref, posb, nb, nw, h, rate, H, vw_top * h, dgam1, thr2, sweeps, glag,
                                          elanes, gcounts)
            e = eout[0]
            worst = 1.0 if nbad > 0 else 0.0
        elif fast:
            nbad = pair_rows(pos, pi8, pj8, S, iS, L, rate * h, trows, eout)
            pull_rows(rowptr, jptr, jq, trows, acc)
            e = eout[0]
            worst = 1.0 if nbad > 0 else 0.0
        elif fused:
            if sweeps > 0 and kp.shape[1] != pi.size:
                kp = np.zeros((3, pi.size))
            e, worst = mf_pass_2d(pos, radius, sinv, pi, pj, L, alpha, nb, nw, integ == TRAP_BLOCK, rate * h,
                                  f, bxx, bxy, byy, cx, cy, sweeps > 0, kp)
        else:
            e, worst = forces_and_stiffness(pos, radius, pi, pj, L, alpha, f, kb, contact)
        e += e_wall
        if not np.isfinite(e) or worst > MAX_RELATIVE_OVERLAP:
            status = BLOWUP
            break
        sig, P = wall_observables(acc if fast else f, nb, nw)
        done = step >= step_end or t >= t_end
        # --- recording
        if istate[IS_PREV] == 0:
            forced = True
            istate[IS_PREV] = 1
        else:
            ext = False
            de = e - fs[FS_E]
            if de != 0.0:
                dn = 1 if de > 0 else -1
                if istate[IS_DIRE] != 0 and dn != istate[IS_DIRE]:
                    ext = True
                    if dn > 0:
                        istate[IS_DROPS] += 1  # a decreasing run of E ended: a raw event (no noise floor)
                istate[IS_DIRE] = dn
            ds = sig - fs[FS_SIG]
            if ds != 0.0:
                dn = 1 if ds > 0 else -1
                if istate[IS_DIRS] != 0 and dn != istate[IS_DIRS]:
                    ext = True
                istate[IS_DIRS] = dn
            if ext and extrema and istate[IS_LAST] != step - 1:
                m = _emit(step - 1, fs[FS_PT], fs[FS_PSTRAIN], fs[FS_E], fs[FS_SIG], fs[FS_P], rec_step, rec_val, m)
                istate[IS_LAST] = step - 1
            forced = (done and (final or t >= t_end)) or (stride > 0 and step % stride == 0)
            g = istate[IS_GRID]
            while g < grid.size and grid[g] <= t:
                forced = True
                g += 1
            istate[IS_GRID] = g
        # a chunk that ended on its step budget is re-entered at the same step: write it once
        if forced and istate[IS_LAST] != step:
            m = _emit(step, t, strain, e, sig, P, rec_step, rec_val, m)
            istate[IS_LAST] = step
        fs[FS_PT] = t
        fs[FS_PSTRAIN] = strain
        fs[FS_E] = e
        fs[FS_SIG] = sig
        fs[FS_P] = P
        if frame_every > 0 and istate[IS_LASTFRAME] != step and (
                step % frame_every == 0 or (done and (final or t >= t_end))):
            istate[IS_LASTFRAME] = step
            frame_step[nf] = step
            frame_time[nf] = t
            for i in range(n):
                for a in range(d):
                    frames[nf, i, a] = pos[i, a] + (image[i, a] * L if a != 1 else 0.0)
            nf += 1
        if done:
            status = DONE
            break
        # --- one step
        if fast:
            # displacement, move and rebuild test in one pass (pairpass.step_move; the group kernel did
            # them above) into the other position buffer, which becomes the current one only if every
            # displacement is finite
            if not groups:
                if sweeps > 0:
                    block_rows(acc, nb, h, rate, minv, du)
                    for sweep in range(sweeps):
                        if sweep % 2 == 0:
                            jacobi_rows(rowptr, jptr, jq, pi, pj, trows, acc, minv, du, du2, nb, h)
                        else:
                            jacobi_rows(rowptr, jptr, jq, pi, pj, trows, acc, minv, du2, du, nb, h)
                    kind = STEP_AFFINE
                nfin, far = step_move(kind, acc, du2 if sweeps % 2 == 1 else du, pos, ref, posb, nb, nw, h, rate, H,
                                      vw_top * h, dgam1, thr2)
            if nfin > 0:
                status = BLOWUP
                break
            pos, posb = posb, pos
            flips += 1
            due = 1 if far > 0 or thr2 < 0.0 else 0
            fs[FS_T] = t + h
            fs[FS_STRAIN] = strain + rate * h
            istate[IS_STEP] = step + 1
            continue
        elif fused:
            hh = 0.5 * h
            if integ == EULER:
                for i in range(nb):
                    dr[i, 0] = h * (f[i, 0] + rate * (pos[i, 1] - 0.5 * H))
                    dr[i, 1] = h * f[i, 1]
            else:
                for i in range(nb):
                    # co-moving block trapezoid: dr = a + du with a the affine displacement and
                    # (I - h/2 D_i) du_i = h F_i + h/2 c_i  (D_i holds d v_x / d y = rate too)
                    m00 = 1.0 - hh * bxx[i]
                    m01 = -hh * (bxy[i] + rate)
                    m10 = -hh * bxy[i]
                    m11 = 1.0 - hh * byy[i]
                    b0 = h * f[i, 0] + hh * cx[i]
                    b1 = h * f[i, 1] + hh * cy[i]
                    det = m00 * m11 - m01 * m10
                    du[i, 0] = (m11 * b0 - m01 * b1) / det
                    du[i, 1] = (m00 * b1 - m10 * b0) / det
                for sweep in range(sweeps):
                    _jacobi_sweep(pi, pj, kp, nb, hh, rate, h, f, cx, cy, bxx, bxy, byy, du, rhs)
                for i in range(nb):
                    dr[i, 0] = du[i, 0] + h * rate * (pos[i, 1] - 0.5 * H)
                    dr[i, 1] = du[i, 1]
        elif integ == EULER or integ == ADAPTIVE:
            it = _velocities(pos, f, pi, pj, kb, contact, vel, nb, H, rate, bet, lap, vw_top, cgtol, cgmax, rhs)
            if it < 0:
                status = SOLVER_FAILED
                break
            istate[IS_CGIT] += it
        if fused:
            pass
        elif integ == EULER:
            for i in range(nb):
                for a in range(d):
                    dr[i, a] = h * vel[i, a]
        elif integ == TRAP_BLOCK:
            # diagonal blocks of J, and h/2 c_i: the prescribed wall motion across the step
            blocks[:] = 0.0
            for i in range(nb):
                for a in range(d):
                    rhs[i, a] = 0.0
            # co-moving form, as in mf_pass_2d: h/2 c_i with c_i = sum_j K_ij (a_i - a_j)
            for k in range(pi.size):
                if contact[k]:
                    i, j = pi[k], pj[k]
                    blocks[i] += kb[k]
                    rel = h * rate * (pos[i, 1] - pos[j, 1])
                    for a in range(d):
                        rhs[i, a] += 0.5 * h * kb[k, a, 0] * rel
                    if j < nb:
                        blocks[j] += kb[k]
                        for a in range(d):
                            rhs[j, a] -= 0.5 * h * kb[k, a, 0] * rel
            for i in range(nb):
                for a in range(d):
                    for b in range(d):
                        Mi[a, b] = -0.5 * h * blocks[i, a, b]
                    Mi[a, a] += 1.0
                    bi[a] = h * f[i, a] + rhs[i, a]
                Mi[0, 1] -= 0.5 * h * rate
                _solve_small(Mi, bi, xs)
                for a in range(d):
                    dr[i, a] = xs[a]
                dr[i, 0] += h * rate * (pos[i, 1] - 0.5 * H)
        else:
            while True:
                for i in range(nb):
                    for a in range(d):
                        rhs[i, a] = h * f[i, a]
                    rhs[i, 0] += h * bet * rate * ((pos[i, 1] - 0.5 * H) + 0.5 * drprev[i, 1])
                for k in range(pi.size):
                    if contact[k] and pj[k] >= nb:
                        i, j = pi[k], pj[k]
                        sgn = -1.0 if j < nb + nw else 1.0
                        for a in range(d):
                            rhs[i, a] -= 0.5 * h * kb[k, a, 0] * sgn * vw_top * h
                        if lap != 0.0:
                            rhs[i, 0] += h * sgn * vw_top
                for i in range(nb):
                    for a in range(d):
                        dr[i, a] = drprev[i, a]
                it = cg_solve(dr, rhs, pi, pj, kb, contact, nb, bet, lap, 0.5 * h, cgtol, cgmax)
                if it < 0:
                    status = SOLVER_FAILED
                    break
                istate[IS_CGIT] += it
                if integ != ADAPTIVE:
                    break
                err = 0.0
                for i in range(nb):
                    s = 0.0
                    for a in range(d):
                        u = dr[i, a] - h * vel[i, a]
                        s += u * u
                    err = max(err, s)
                err = np.sqrt(err)
                if not np.isfinite(err):
                    status = BLOWUP  # a NaN would make the step shrink forever
                    break
                fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * np.sqrt(tol / err)))
                if err <= tol:
                    if not clipped:
                        fs[FS_H] = min(hmax, h * fac)
                    break
                istate[IS_REJECT] += 1
                h *= fac
                fs[FS_H] = h
                clipped = False
            if status != RUNNING:
                break
        # one pass: the finiteness check (sum of |dr| is NaN/inf iff some entry is) and the update
        tot = 0.0
        for i in range(nb):
            for a in range(d):
                tot += abs(dr[i, a])
        if not np.isfinite(tot):
            status = BLOWUP
            break
        for i in range(nb):
            for a in range(d):
                pos[i, a] += dr[i, a]
                drprev[i, a] = dr[i, a]
        for i in range(nb, nb + nw):
            pos[i, 0] -= vw_top * h
        for i in range(nb + nw, n):
            pos[i, 0] += vw_top * h
        fs[FS_T] = t + h
        fs[FS_STRAIN] = strain + rate * h
        istate[IS_STEP] = step + 1
        due = -1
    if flips % 2 == 1:
        posb[:, :] = pos  # posb is the caller's array again: leave the state there
    counts[0] = m
    counts[1] = nf
    return status, pi, pj


# ----------------------------------------------------------------------------
# Python layer: validated settings and the owner of the state
# ----------------------------------------------------------------------------
import dataclasses  # noqa: E402
import math  # noqa: E402


class BlowUpError(RuntimeError):
    """The integration produced NaN/inf or an impossible overlap.

    Attributes ``step``, ``time``, ``integrator``, ``h`` and ``h_stable`` name
    where it happened and a step size that the stiffness allows.
    """

    def __init__(self, step, time, integrator, h, h_stable, reason):
        self.step, self.time, self.integrator, self.h, self.h_stable = step, time, integrator, h, h_stable
        super().__init__(f"{reason} at step {step} (t = {time:.6g} tau_d) with integrator '{integrator}' "
                         f"and h = {h:.3g}; a step of h <= {h_stable:.3g} is stable for this packing")


@dataclasses.dataclass(frozen=True)
class IntegratorSettings:
    """How Eq. 3 is integrated.

    Parameters
    ----------
    integrator : {'euler', 'trapezoid-block', 'trapezoid-jacobi', 'trapezoid', 'adaptive'}
    dt : float
        Step size (tau_d); the first step for 'adaptive'.
    tol : float
        Local error tolerance of 'adaptive' (length units, max over bubbles).
    dt_max : float
        Largest step 'adaptive' may take.
    drag : {'mean-field', 'contact'}
    beta : float
        Background drag of the contact closure (Eq. 4's beta2 / b), > 0.
    skin : float
        Verlet skin (length units).
    cg_tol, cg_maxit : float, int
        Relative residual and iteration cap of the sparse solves.
    sweeps : int
        Block-Jacobi corrections of 'trapezoid-jacobi' (1 gives second order).
    kernel : {'auto', 'vector', 'scalar'}
        How the forces are evaluated for 2-D, mean-field, harmonic (alpha = 2)
        runs with 'euler', 'trapezoid-block' or 'trapezoid-jacobi': 'vector'
        uses the vector passes (``simcore.bubblepass`` from ``GROUP_MIN_BUBBLES``, ``simcore.pairpass``
        below it and in boxes too narrow for fixed periodic images); 'scalar' the one-sweep
        scalar pass ``mf_pass_2d`` (same physics; other summation order, no fused multiply-adds);
        'auto' (default) the vector pass, which measured faster at every size
        (``VECTOR_INTEGRATORS``).  Other scenes have one kernel and ignore this.
    """

    integrator: str = "trapezoid-jacobi"
    dt: float = 0.1
    tol: float = 1e-6
    dt_max: float = 50.0
    drag: str = "mean-field"
    beta: float = 1e-3
    skin: float = 0.3
    cg_tol: float = 1e-13
    cg_maxit: int = 2000
    sweeps: int = 2
    kernel: str = "auto"

    def __post_init__(self):
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {list(KERNELS)}, got {self.kernel!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {sorted(INTEGRATORS)}, got {self.integrator!r}")
        if self.drag not in CLOSURES:
            raise ValueError(f"drag must be one of {sorted(CLOSURES)}, got {self.drag!r}")
        if self.drag == "contact" and self.integrator in ("trapezoid-block", "trapezoid-jacobi"):
            raise ValueError(f"{self.integrator} is defined for the mean-field drag only; "
                             "use integrator='trapezoid' (full sparse Jacobian) with drag='contact'")
        if not (isinstance(self.sweeps, (int, np.integer)) and 0 <= self.sweeps <= 20):
            raise ValueError(f"sweeps must be an integer in [0, 20], got {self.sweeps!r}")
        for name in ("dt", "tol", "dt_max", "skin", "cg_tol", "beta"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")


def default_settings(dim: int = 2, drag: str = "mean-field", **kw) -> IntegratorSettings:
    """The recommended integrator for a scene (docs/integrators.md).

    2-D mean-field: 'trapezoid-jacobi' at h = 0.1 (second order, about 2x
    the cost of an Euler step, 15x smaller error).  Otherwise (3-D, contact
    drag): the full 'trapezoid', whose sparse solve handles both.
    """
    name = "trapezoid-jacobi" if (dim == 2 and drag == "mean-field") else "trapezoid"
    return IntegratorSettings(**{"integrator": name, "drag": drag, **kw})


def stable_step(pos, radius, pi, pj, L, alpha):
    """Largest explicit-Euler step the stiffness allows, ``2 / lambda_max``.

    ``lambda_max`` is bounded by Gershgorin: ``max_i 2 sum_j ||K_ij||_1``.
    """
    from .forces import forces_and_stiffness as fk

    n, d = pos.shape
    kb = np.zeros((pi.size, d, d))
    c = np.zeros(pi.size, np.bool_)
    fk(pos, radius, pi, pj, L, alpha, np.zeros((n, d)), kb, c)
    row = np.zeros(n)
    norms = np.abs(kb).sum(axis=2).max(axis=1)
    np.add.at(row, pi, 2 * norms)
    np.add.at(row, pj, 2 * norms)
    lam = row.max() if row.size else 0.0
    return 2.0 / lam if lam > 0 else math.inf


@dataclasses.dataclass(frozen=True)
class Geometry:
    """What the time loop needs to know of a system's layout (bulk first, then walls)."""

    L: float
    H: float
    alpha: float
    n_bulk: int
    n_wall: int

    @classmethod
    def of(cls, system) -> "Geometry":
        p = system.params
        return cls(p.L, p.H, p.alpha, p.n_bulk, p.n_wall)


class Runner:
    """Owns the dynamical state of one system and advances it chunk by chunk.

    Everything the kernel needs to continue is held in arrays (positions,
    images, list, warm starts, the recorder's state), so a run written to
    disk and read back continues bit for bit (see :mod:`simcore.runfile`).

    Parameters
    ----------
    system : simcore.system.System
        An equilibrated system (its ``pos`` is copied).
    settings : IntegratorSettings
    rate : float
        Imposed strain rate (Deborah number); walls move at ``+-rate H / 2``.
    e_wall : float
        Energy of the frozen springs inside the walls (added to E).
    strain0 : float
        Strain at t = 0 (the step of a step-strain run).
    """

    def __init__(self, system, settings: IntegratorSettings, rate: float = 0.0, e_wall: float = 0.0,
                 strain0: float = 0.0, stride: int = 0, frame_every: int = 0, grid=None,
                 buffer: int = 65536, frame_buffer: int = 64, geometry: Geometry | None = None,
                 extrema: bool = True):
        if not math.isfinite(rate) or rate < 0:
            raise ValueError(f"rate must be a finite number >= 0, got {rate!r}")
        p = geometry or Geometry.of(system)
        self.geometry = p
        if settings.integrator == "trapezoid-jacobi" and system.pos.shape[1] != 2:
            raise ValueError("trapezoid-jacobi is implemented in 2-D; use 'trapezoid' in 3-D")
        self.system = system
        self.settings = settings
        self.rate = float(rate)
        self.pos = np.ascontiguousarray(system.pos, dtype=np.float64).copy()
        n, d = self.pos.shape
        self.radius = system.radius
        self.group = system.role.astype(np.int8)
        self.image = np.zeros((n, d), np.int64)
        self.ref = self.pos.copy()
        self.pi, self.pj = build_pairs(self.pos, self.radius, p.L, settings.skin, self.group)
        self.vel = np.zeros((n, d))
        self.drprev = np.zeros((n, d))
        self.fp = np.zeros(N_FP)
        self.fp[[FP_L, FP_H, FP_ALPHA, FP_SKIN, FP_RATE, FP_BETA, FP_H0, FP_TOL, FP_HMAX, FP_TEND, FP_EWALL, FP_CGTOL]] = [
            p.L, p.H, p.alpha, settings.skin, rate, settings.beta, settings.dt, settings.tol, settings.dt_max,
            math.inf, e_wall, settings.cg_tol]
        self.ip = np.zeros(N_IP, np.int64)
        self.ip[[IP_NBULK, IP_NWALL, IP_CLOSURE, IP_INTEG, IP_STEP_END, IP_STRIDE, IP_FRAME_EVERY, IP_CGMAX, IP_FINAL,
                 IP_EXTREMA, IP_SWEEPS, IP_KERNEL]] = [
            p.n_bulk, p.n_wall, CLOSURES[settings.drag], INTEGRATORS[settings.integrator], 0, stride, frame_every,
            settings.cg_maxit, 1, int(extrema), settings.sweeps, _kernel_code(settings.kernel, settings.integrator)]
        self.fs = np.zeros(N_FS)
        self.fs[FS_H] = settings.dt
        self.fs[FS_STRAIN] = strain0
        self.fs[FS_SREF] = strain0
        self.istate = np.zeros(N_IS, np.int64)
        self.istate[IS_LAST] = -1
        self.istate[IS_LASTFRAME] = -1
        self.istate[IS_REBUILDS] = 1
        self.grid = np.zeros(0) if grid is None else np.asarray(grid, np.float64)
        self.rec_step = np.zeros(buffer, np.int64)
        self.rec_val = np.zeros((buffer, 5))
        self.frame_step = np.zeros(frame_buffer, np.int64)
        self.frame_time = np.zeros(frame_buffer)
        self.frames = np.zeros((frame_buffer if frame_every else 0, n, d))
        if not frame_every:
            self.frame_step = np.zeros(0, np.int64)
            self.frame_time = np.zeros(0)
        self.counts = np.zeros(2, np.int64)

    # -- state access
    @property
    def step(self) -> int:
        return int(self.istate[IS_STEP])

    @property
    def time(self) -> float:
        return float(self.fs[FS_T])

    @property
    def strain(self) -> float:
        return float(self.fs[FS_STRAIN])

    @property
    def rebuilds(self) -> int:
        return int(self.istate[IS_REBUILDS])

    @property
    def raw_drops(self) -> int:
        """Completed decreasing runs of E so far (progress display; events proper need the noise floor)."""
        return int(self.istate[IS_DROPS])

    def unwrapped(self) -> np.ndarray:
        """Positions with the periodic images added back, (n, d)."""
        out = self.pos + self.image * self.geometry.L
        out[:, 1] = self.pos[:, 1]
        return out

    def advance(self, steps: int | None = None, until: float | None = None, on_chunk=None, final: bool = True):
        """Run ``steps`` more steps or up to time ``until``, whichever comes first.

        ``on_chunk(samples, frames)`` receives each flushed buffer:
        ``samples = (step (m,), values (m, 5): t, strain, E, sigma, P)`` and
        ``frames = (step (k,), time (k,), positions (k, n, d))``.  Without it the
        samples are returned concatenated.  ``final=False`` marks the end of
        this call as a chunk boundary, not the end of the run: its last step
        is then not written unless the recording rule asks for it.

        Raises
        ------
        BlowUpError
            After flushing everything recorded up to the failing step (to
            ``on_chunk``, or in the error's ``partial`` attribute).
        """
        if steps is None and until is None:
            raise ValueError("give steps or until")
        self.ip[IP_STEP_END] = self.step + steps if steps is not None else np.iinfo(np.int64).max
        self.fp[FP_TEND] = until if until is not None else math.inf
        self.ip[IP_FINAL] = int(final)
        kept = []
        while True:
            status, self.pi, self.pj = run_chunk(
                self.pos, self.image, self.ref, self.radius, self.group, self.pi, self.pj, self.vel, self.drprev,
                self.fp, self.ip, self.fs, self.istate, self.grid, self.rec_step, self.rec_val,
                self.frame_step, self.frame_time, self.frames, self.counts)
            m, k = int(self.counts[0]), int(self.counts[1])
            samples = (self.rec_step[:m].copy(), self.rec_val[:m].copy())
            frames = (self.frame_step[:k].copy(), self.frame_time[:k].copy(), self.frames[:k].copy())
            self.counts[:] = 0
            if on_chunk is not None:
                on_chunk(samples, frames)
            else:
                kept.append((samples, frames))
            if status == BUFFER_FULL:
                continue
            if status in (BLOWUP, SOLVER_FAILED):
                p = self.geometry
                reason = "non-finite positions or an overlap beyond %g (R_i + R_j)" % MAX_RELATIVE_OVERLAP \
                    if status == BLOWUP else "the sparse solve did not converge"
                h_st = stable_step(self.pos, self.radius, self.pi, self.pj, p.L, p.alpha)
                err = BlowUpError(self.step, self.time, self.settings.integrator, float(self.fs[FS_H]), h_st, reason)
                # what was recorded before the failing step travels with the error, so nothing is lost
                err.partial = _concat(kept) if on_chunk is None else None
                raise err
            break
        if on_chunk is None:
            return _concat(kept)
        return None


def _kernel_code(kernel, integrator):
    """``ip[IP_KERNEL]`` for ``IntegratorSettings.kernel`` and the integrator: 0 vector, 1 scalar."""
    if kernel == "auto":
        return 0 if integrator in VECTOR_INTEGRATORS else 1
    return 0 if kernel == "vector" else 1


def _concat(kept):
    steps = np.concatenate([s[0][0] for s in kept]) if kept else np.zeros(0, np.int64)
    vals = np.concatenate([s[0][1] for s in kept]) if kept else np.zeros((0, 5))
    fstep = np.concatenate([s[1][0] for s in kept]) if kept else np.zeros(0, np.int64)
    ftime = np.concatenate([s[1][1] for s in kept]) if kept else np.zeros(0)
    frames = np.concatenate([s[1][2] for s in kept]) if kept else np.zeros((0, 0, 0))
    return {"step": steps, "time": vals[:, 0], "strain": vals[:, 1], "energy": vals[:, 2],
            "stress": vals[:, 3], "pressure": vals[:, 4],
            "frame_step": fstep, "frame_time": ftime, "frames": frames}
