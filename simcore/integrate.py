"""Time integration of Eq. 3: the equations, and the public names of the integrator.

Equation of motion (b = 1): ``A v = F + beta v_aff + w`` over the bulk bubbles,
with ``v_aff = rate (y - H/2) x_hat`` the imposed affine flow and the walls
moving rigidly at ``+-rate H / 2`` (prescribed).  The drag closures differ in
``A`` and ``beta`` (docs/model.md "Equation of motion"):

``mean-field`` (the paper's):  ``A = I``, ``beta = 1``, ``w = 0``: ``v = F + v_aff``.
``contact``:  ``A = beta I + Lap``, where ``Lap`` is the graph Laplacian of the
    contacts (``(Lap v)_i = sum_{j in contacts} (v_i - v_j)``, wall partners
    entering through ``w_i = sum_{wall j} v_j``).  That is the *unnormalised*
    form ``b sum_j (v_i - v_j) = F_i`` plus a small background drag
    ``beta (v_i - v_aff)``: exactly the 1-D chain of paper Eq. 4 with
    ``beta1 = b`` and ``beta2 = beta b`` (default ``beta = 1e-3``; it must be
    > 0, ``IntegratorSettings``).  The unnormalised form was chosen over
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
                     against neighbours that in truth move along (benchmarks/bench_accuracy.py
                     measures the stress error it makes).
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

Where each piece lives: the settings in :mod:`simcore.settings`, the state
record in :mod:`simcore.state`, the loop in :mod:`simcore.loop`, one stepper
per scheme in :mod:`simcore.steppers` (and the vector ones in
:mod:`simcore.accel`), the owner of a run in :mod:`simcore.runner`.
"""
from __future__ import annotations

from .runner import BlowUpError, Geometry, Runner, stable_step
from .settings import (CLOSURES, DEFAULT_DT, INTEGRATORS, KERNELS, VECTOR_INTEGRATORS, IntegratorSettings,
                       default_settings)

__all__ = ["BlowUpError", "Geometry", "Runner", "stable_step", "CLOSURES", "DEFAULT_DT", "INTEGRATORS", "KERNELS",
           "VECTOR_INTEGRATORS", "IntegratorSettings", "default_settings"]
