"""``rkc`` with local substeps (:mod:`simcore.steppers.localsteps`) on the group kernels: the global step, its
error and the exact energies within a long step by the vector pass of :mod:`.chebyshev`; the substeps on their
few pairs by the scalar pass."""
from __future__ import annotations

import collections

from ..config import jit, jit_glue, rebind
from ..steppers import chebyshev as scalar
from ..steppers import localsteps as local
from ..steppers.rosenbrock import control_with
from . import chebyshev as vc
from .bubblepass import neighbour_groups

#: the list builder of this stepper's loop (simcore.steppers)
BUILD_PAIRS = vc.BUILD_PAIRS

VectorLocalRKC = collections.namedtuple("VectorLocalRKC", list(vc.VectorRKC._fields) + ["inner"])


def new(n, nb, vel, drprev, radius):
    """A :class:`VectorLocalRKC` for ``n`` bubbles (``nb`` bulk)."""
    return VectorLocalRKC(*vc.new(n, nb, vel, drprev, radius), local.new_inner())


@jit
def vlocal_refresh(s, pos, radius, pi, pj, prm):
    """:func:`.chebyshev.vrkc_refresh` for a :class:`VectorLocalRKC`."""
    g = neighbour_groups(pi, pj, radius, pos.shape[0], prm.nb, pos, prm.L)
    return VectorLocalRKC(*scalar.refreshed(s, radius, pi, pj, prm), *g, s.acc, s.eout, s.elanes, s.counts, s.inner)


_exact = jit_glue(rebind(local._exact_samples.py_func, "vlocal_exact_samples", force_pass=vc.vector_forces))
_after = jit_glue(rebind(local.local_after_try.py_func, "vlocal_after_try", force_pass=vc.vector_forces,
                         _exact_samples=_exact))
vlocal_attempt = jit(rebind(scalar.rkc_attempt.py_func, "vlocal_attempt", force_pass=vc.vector_forces,
                            force_tables=vc.vector_tables, after_try=_after))
vlocal_evaluate = jit_glue(rebind(local.local_evaluate.py_func, "vlocal_evaluate", base_evaluate=vc.vrkc_evaluate))
_advance = jit_glue(rebind(scalar.rkc_advance.py_func, "vlocal_rkc_advance", current_rho=vc.vector_rho,
                           end_forces=vc.vector_end_forces,
                           _control=control_with(vlocal_attempt, "VectorLocalRKC", keeps_margin=True,
                                                 warm_start=False)))
vlocal_advance = jit_glue(rebind(local.local_advance.py_func, "vlocal_advance", base_advance=_advance))

IMPL = {"VectorLocalRKC": (vlocal_refresh, vlocal_evaluate, vlocal_advance, local.local_inner)}
