"""The owner of a run's state: picks the stepper, holds the buffers, calls the time loop chunk by chunk."""
from __future__ import annotations

import dataclasses
import math
import os
import sys

import numpy as np

from . import config
from .cells import pairs_builder
from .forces import MAX_RELATIVE_OVERLAP
from .loop import BLOWUP, BUFFER_FULL, SOLVER_FAILED, UNSTABLE, loop_for
from .recorder import MAX_INNER, new_buffers
from .settings import IntegratorSettings, check_count, check_positive, loop_params
from .stability import Guard, check_every
from .system import outside_walls
from .state import new_state


class BlowUpError(RuntimeError):
    """The integration produced NaN/inf or an impossible overlap, or the stability watch stopped it.

    Attributes ``step``, ``time``, ``integrator``, ``h`` and ``h_stable`` name
    where it happened and the scheme's largest stable step for the packing
    (:mod:`simcore.stability`, computed at the start of the run or at its
    last check; inf for the A-stable schemes); ``partial`` holds what was
    recorded before it, ``valid_until`` the first step whose record is not
    sound (the failing step, or where the watch's window began).
    """

    def __init__(self, step, time, integrator, h, h_stable, reason):
        self.step, self.time, self.integrator, self.h, self.h_stable = step, time, integrator, h, h_stable
        self.valid_until = step
        if math.isfinite(h_stable):
            advice = f"the largest stable step of '{integrator}' for this packing is {h_stable:.4g}"
        else:
            advice = f"'{integrator}' has no stability limit; a smaller step or tolerance resolves the overlap"
        super().__init__(f"{reason} at step {step} (t = {time:.6g} tau_d) with integrator '{integrator}' "
                         f"and h = {h:.3g}; {advice}")


class UnstableRunError(BlowUpError):
    """The run's step became unstable: the watch saw a growing oscillation, or the bound fell below the step."""


def stable_step(pos, radius, pi, pj, L, alpha, n_bulk=None, integrator="euler", drag="mean-field", beta=1e-3,
                sweeps=2):
    """The largest stable step of ``integrator`` for this packing (:func:`simcore.stability.largest_stable_step`).

    ``n_bulk`` (default: every bubble) bubbles come first and move; the rest are held.
    """
    from .stability import bulk_matrices, largest_stable_step

    nb = pos.shape[0] if n_bulk is None else int(n_bulk)
    K, A = bulk_matrices(pos, radius, pi, pj, L, alpha, nb, drag == "contact", beta)
    return largest_stable_step(integrator, K, A, sweeps, pos.shape[1])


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


def scalar_scheme(settings, n, d, nb, m, vel, drprev, radius):
    """The scalar stepper of ``settings`` (``simcore.steppers``) for ``n`` bubbles, ``m`` listed pairs."""
    integ = settings.integrator
    if d == 2 and settings.drag == "mean-field" and integ in ("euler", "trapezoid-block", "trapezoid-jacobi"):
        from .steppers import meanfield
        return meanfield.new_explicit(n, drprev) if integ == "euler" else meanfield.new_block(n, nb, drprev)
    if integ == "euler":
        from .steppers import explicit
        return explicit.new(n, d, m, vel, drprev)
    if integ == "trapezoid-block":
        from .steppers import block
        return block.new(n, d, m, nb, vel, drprev)
    if integ == "rkc":
        from .steppers import chebyshev, localsteps
        return (localsteps if settings.local_steps else chebyshev).new(n, nb, vel, drprev, radius)
    if integ == "rosenbrock3":
        from .steppers import rosenbrock
        return rosenbrock.new_ros34_2d(n, nb, vel, drprev, radius)
    if integ == "rosenbrock":
        from .steppers import rosenbrock
        if d == 2 and settings.drag == "mean-field":
            return rosenbrock.new_meanfield_2d(n, nb, vel, drprev, radius)
        return rosenbrock.new(n, d, m, nb, vel, drprev, radius)
    from .steppers import implicit
    return implicit.new(integ == "adaptive", n, d, m, vel, drprev)


def vector_scheme(settings, geometry, radius, vel, drprev):
    """The vector stepper of ``settings`` (``simcore.accel``): group kernels where they apply; None for an ``rkc``
    run where they do not (it takes the scalar stepper)."""
    from .accel import GROUP_MIN_BUBBLES
    from .accel.bubblepass import fixed_images_valid

    integ = settings.integrator
    if integ == "trapezoid-jacobi" and settings.sweeps == 0:
        integ = "trapezoid-block"  # the same block solve without corrections
    n, skin = radius.size, settings.skin
    rmax = float(radius.max())
    grouped = fixed_images_valid(geometry.L, rmax, skin) and n >= GROUP_MIN_BUBBLES[integ]
    if integ == "rkc":
        from .accel import chebyshev, localsteps
        mod = localsteps if settings.local_steps else chebyshev
        return mod.new(n, geometry.n_bulk, vel, drprev, radius) if grouped else None
    from .accel import steppers
    return steppers.new(integ, grouped, n, geometry.n_bulk, 2.0 * rmax + skin)


#: a ``frame_every`` this large writes the first and last frames only (the protocols' "no frames between")
FRAMES_AT_ENDS_ONLY = 10**18

_VECTOR_FAILED = []  # the reason, once the vector backend failed to compile in this process
_RAN = set()  # the stepper classes whose loop has run in this process: a later error of theirs is not a compile error


def _compile_failure(exc) -> bool:
    """Whether ``exc`` came from compiling the vector backend (numba, llvmlite or the IR builders of
    :mod:`simcore.accel`, whose Python code runs only while numba generates code), not from running it."""
    from numba.core.errors import NumbaError

    if isinstance(exc, NumbaError):
        return True
    accel = os.path.dirname(os.path.abspath(__file__)) + os.sep + "accel" + os.sep
    tb = exc.__traceback__
    while tb is not None:
        name = os.path.abspath(tb.tb_frame.f_code.co_filename)
        if "llvmlite" in name or name.startswith(accel):
            return True
        tb = tb.tb_next
    return False


def _checked_pairs(pairs, n):
    """``pairs = (pi, pj)`` as contiguous int64 arrays, or a ValueError: equal lengths, ``0 <= pi, pj < n``,
    no pair of a bubble with itself."""
    pi, pj = (np.ascontiguousarray(a, dtype=np.int64) for a in pairs)
    if pi.ndim != 1 or pj.shape != pi.shape:
        raise ValueError(f"pairs must be two 1-D arrays of one length, got shapes {pi.shape} and {pj.shape}")
    if pi.size and (min(pi.min(), pj.min()) < 0 or max(pi.max(), pj.max()) >= n or np.any(pi == pj)):
        raise ValueError(f"pairs must hold distinct bubbles in [0, {n})")
    return pi, pj


class Runner:
    """Owns the dynamical state of one system and advances it chunk by chunk.

    Everything the time loop needs to continue is held in arrays (positions,
    images, list, warm starts) and the record ``state`` (:mod:`simcore.state`),
    so a run written to disk and read back continues bit for bit.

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
    stride, frame_every, grid, extrema
        The recording rule (:mod:`simcore.recorder`).
    guard : bool
        Check the step against the scheme's stability bound for ``system``'s
        packing now (``settings.stability``; :class:`simcore.stability.Guard`):
        a ``dt`` above it raises :class:`simcore.stability.UnstableStepError`
        before any step.  A resumed run passes False (its checkpoint holds the
        step it was checked with).
    pairs : (pi, pj), optional
        The first Verlet list (int64, of ``build_pairs``' form), when the caller
        has it; else the run's list builder makes it.
    """

    def __init__(self, system, settings: IntegratorSettings, rate: float = 0.0, e_wall: float = 0.0,
                 strain0: float = 0.0, stride: int = 0, frame_every: int = 0, grid=None,
                 buffer: int = 65536, frame_buffer: int = 64, geometry: Geometry | None = None,
                 extrema: bool = True, guard: bool = True, pairs=None):
        self.rate = check_positive("rate", rate, allow_zero=True)
        self.geometry = p = geometry or Geometry.of(system)
        self.system, self.settings = system, settings
        self.pos = np.ascontiguousarray(system.pos, dtype=np.float64).copy()
        n, d = self.pos.shape
        settings.check_dim(d)
        if settings.local_steps and 0 < frame_every < FRAMES_AT_ENDS_ONLY:
            raise ValueError("frame_every does not combine with local_steps: a step's samples within it count as "
                             "steps, so the steps that are multiples of frame_every are irregular in time")
        if settings.local_steps and buffer < 2 * MAX_INNER + 8:
            raise ValueError(f"buffer must hold at least {2 * MAX_INNER + 8} samples with local_steps (the samples "
                             f"one step records within it), got {buffer}")
        _check_system(self.pos, system.radius, system.role, p)
        for name, v in (("e_wall", e_wall), ("strain0", strain0)):
            if not math.isfinite(float(v)):
                raise ValueError(f"{name} must be finite, got {v!r}")
        check_count("stride", stride)
        check_count("frame_every", frame_every)
        self.radius = system.radius
        self.group = system.role.astype(np.int8)
        self.image = np.zeros((n, d), np.int64)
        self.ref = self.pos.copy()
        self.vector = settings.uses_vector_kernel(d, p.alpha, n) and not _VECTOR_FAILED
        self.pi, self.pj = self._first_list() if pairs is None else _checked_pairs(pairs, n)
        self.vel = np.zeros((n, d))
        self.drprev = np.zeros((n, d))
        self.e_wall, self.stride, self.frame_every, self.extrema = float(e_wall), int(stride), int(frame_every), extrema
        self.guard = Guard(settings, p, d)
        self._start = self.pos.copy()  # the packing the run starts from (its bound is the one quoted)
        h0 = self.guard.first_step(settings.dt, self.pos, self.radius, self.pi, self.pj) if guard else settings.dt
        self.state = new_state(h0, strain0)
        self.grid = np.zeros(0) if grid is None else np.asarray(grid, np.float64)
        self.buffers = new_buffers(n, d, buffer, frame_buffer, bool(frame_every))
        self._new_scheme()

    def _first_list(self):
        """The Verlet list, by the builder the run's loop uses (the vector one tests candidates in lanes; same list)."""
        args = (self.pos, self.radius, self.geometry.L, self.settings.skin, self.group)
        if self.vector:
            try:
                from .accel.cells8 import build_pairs_lanes

                with config.compiling("the vector list build"):
                    return build_pairs_lanes(*args)
            except Exception as exc:  # the vector backend failing on an llvmlite it was not written for
                self._fall_back(exc)
        return pairs_builder(self.pos.shape[1])(*args)

    def _new_scheme(self):
        n, d = self.pos.shape
        if self.vector:
            try:
                with config.compiling("the vector stepper's tables"):
                    scheme = vector_scheme(self.settings, self.geometry, self.radius, self.vel, self.drprev)
                if scheme is not None:
                    self.scheme = scheme
                    self.posb = np.empty((n, d))
                    return
                self.vector = False  # 'rkc' where the group kernels do not apply: the scalar stepper
            except Exception as exc:  # the vector backend failing on an llvmlite it was not written for
                self._fall_back(exc)
        self.scheme = scalar_scheme(self.settings, n, d, self.geometry.n_bulk, self.pi.size, self.vel, self.drprev,
                                    self.radius)
        self.posb = np.empty((0, d))

    def _fall_back(self, exc):
        """Leave the vector backend after ``exc``, a failure to import or compile it (else re-raise)."""
        ran = type(getattr(self, "scheme", None)).__name__ in _RAN
        if not (self.vector and not ran and _compile_failure(exc)):
            raise exc
        _VECTOR_FAILED.append(repr(exc))
        print(f"simcore: the vector kernels failed to compile ({_VECTOR_FAILED[0][:200]}); "
              "running on the scalar kernel (same physics, other summation order)", file=sys.stderr)
        self.vector = False

    # -- state access
    @property
    def step(self) -> int:
        return int(self.state["step"][0])

    @property
    def time(self) -> float:
        return float(self.state["t"][0])

    @property
    def strain(self) -> float:
        return float(self.state["strain"][0])

    @property
    def rebuilds(self) -> int:
        return int(self.state["rebuilds"][0])

    @property
    def raw_drops(self) -> int:
        """Completed decreasing runs of E so far (progress display; events proper need the noise floor)."""
        return int(self.state["drops"][0])

    @property
    def stepper(self) -> str:
        """The name of the stepper this run uses (its scheme's class)."""
        return type(self.scheme).__name__

    def restore(self, arrays: dict, state: np.ndarray):
        """Continue from a checkpoint: its arrays (:data:`simcore.state.ARRAY_FIELDS`) and record."""
        for k, v in arrays.items():
            mine = getattr(self, k)
            if k in ("vel", "drprev"):  # the scalar steppers hold these arrays: fill them in place
                mine[...] = np.asarray(v, dtype=mine.dtype)
            else:
                setattr(self, k, np.array(v, dtype=mine.dtype))
        self.state[...] = state
        self._start = self.pos.copy()

    def unwrapped(self) -> np.ndarray:
        """Positions with the periodic images added back, (n, d)."""
        out = self.pos + self.image * self.geometry.L
        out[:, 1] = self.pos[:, 1]
        return out

    def _check_request(self, steps, until):
        """Refuse, before any step, a request :meth:`advance` cannot meet as asked."""
        if steps is None and until is None:
            raise ValueError("give steps or until")
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0):
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        if until is not None:
            if not isinstance(until, (int, float, np.integer, np.floating)) or math.isnan(until):
                raise ValueError(f"until must be a time (tau_d), got {until!r}")
            if until < self.time:
                raise ValueError(f"until = {until:g} is before the run's time {self.time:g}")

    def advance(self, steps: int | None = None, until: float | None = None, on_chunk=None, final: bool = True):
        """Run ``steps`` more steps or up to time ``until``, whichever comes first (with local steps a step's
        samples within it count as steps, so the budget may be passed by up to ``recorder.MAX_INNER``).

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
        self._check_request(steps, until)
        step_end = self.step + steps if steps is not None else np.iinfo(np.int64).max
        t_end = until if until is not None else math.inf
        kept = []
        while True:
            # the guard's checks fall on multiples of `every` steps, so they do not depend on the chunking
            every = check_every(self.geometry.n_bulk)
            checking = self.guard.mode != "off" and self.step // every < step_end // every
            sub_end = (self.step // every + 1) * every if checking else step_end
            prm = loop_params(self.settings, self.geometry, self.rate, self.e_wall, self.stride, self.frame_every,
                              self.extrema, step_end=sub_end, t_end=t_end, final=final and not checking)
            self._run_to(prm, kept, on_chunk)
            if not checking or self.time >= t_end:
                break
            self._check(kept if on_chunk is None else None)
        return _concat(kept) if on_chunk is None else None

    def _run_to(self, prm, kept, on_chunk):
        """Call the time loop until ``prm``'s end, handing each flushed buffer on; raise on a failure."""
        buf = self.buffers
        while True:
            status = self._chunk(prm)
            m, k = int(buf.counts[0]), int(buf.counts[1])
            samples = (buf.rec_step[:m].copy(), buf.rec_val[:m].copy())
            frames = (buf.frame_step[:k].copy(), buf.frame_time[:k].copy(), buf.frames[:k].copy())
            buf.counts[:] = 0
            if status == UNSTABLE:  # the watched window's samples are not sound: hand on what came before
                first = self._watch_start()
                samples = tuple(x[samples[0] < first] for x in samples)
                frames = tuple(x[frames[0] < first] for x in frames)
            if on_chunk is not None:
                on_chunk(samples, frames)
            else:
                kept.append((samples, frames))
            if status == BUFFER_FULL:
                continue
            if status in (BLOWUP, SOLVER_FAILED, UNSTABLE):
                raise self._blowup(status, kept if on_chunk is None else None)
            return

    def _watch_start(self) -> int:
        """The first step of the watch's open windows (the current step if none is open)."""
        st = self.state[0]
        return int(min(st["osc_start"] if st["osc_count"] else self.step,
                       st["rise_start"] if st["rise_count"] else self.step))

    def _check(self, kept):
        """The guard's check at a multiple of :func:`check_every` steps (when the list was rebuilt since the last one)."""
        if self.rebuilds == self.guard.checked_rebuilds:
            return
        self.guard.checked_rebuilds = self.rebuilds
        h = float(self.state["h"][0])
        new = self.guard.recheck(h, self.pos, self.radius, self.pi, self.pj)
        if new is None:
            err = UnstableRunError(self.step, self.time, self.settings.integrator, h, self.guard.bound,
                                   "the contacts moved the stability bound below the step")
            err.partial = _concat(kept) if kept is not None else None
            raise err
        self.state["h"] = new

    def _chunk(self, prm):
        """One call of the time loop (the first one in a process may compile it; see :func:`config.compiling`)."""
        try:
            with config.compiling(f"the {self.stepper} time loop"):
                status, self.pi, self.pj, self.scheme = loop_for(type(self.scheme))(
                    self.pos, self.posb, self.image, self.ref, self.radius, self.group, self.pi, self.pj, prm,
                    self.state, self.grid, self.buffers, self.scheme)
            _RAN.add(self.stepper)
            return status
        except Exception as exc:
            self._fall_back(exc)  # re-raises anything but a vector compile failure
        self._new_scheme()
        return self._chunk(prm)

    def _blowup(self, status, kept):
        reasons = {BLOWUP: "non-finite positions or an overlap beyond %g (R_i + R_j)" % MAX_RELATIVE_OVERLAP,
                   SOLVER_FAILED: "the sparse solve did not converge",
                   UNSTABLE: "a growing step-to-step oscillation of E (or E rising at zero rate): a numerical "
                             "instability"}
        bound = self.guard.bound
        if math.isnan(bound):  # not computed: the limit at the packing the run started from
            bound = self.guard.bound_of(self._start, self.radius, *pairs_builder(self._start.shape[1])(
                self._start, self.radius, self.geometry.L, self.settings.skin, self.group))
        cls = UnstableRunError if status == UNSTABLE else BlowUpError
        err = cls(self.step, self.time, self.settings.integrator, float(self.state["h"][0]), bound, reasons[status])
        if status == UNSTABLE:
            err.valid_until = self._watch_start()
        # what was recorded before the failing step travels with the error, so nothing is lost
        err.partial = _concat(kept) if kept is not None else None
        return err


def _check_system(pos, radius, role, geometry):
    """Refuse a system the time loop cannot run: non-finite positions, radii not finite and > 0, roles other
    than -1, 0, 1, counts that are not the geometry's (bulk first, then the two walls), a period or
    height not finite and > 0, or a bulk bubble outside the walls' span."""
    g = geometry
    n = pos.shape[0]
    if not (math.isfinite(g.L) and g.L > 0 and math.isfinite(g.H) and g.H > 0):
        raise ValueError(f"the box must have a finite L > 0 and H > 0, got L = {g.L!r}, H = {g.H!r}")
    radius, role = np.asarray(radius, np.float64), np.asarray(role)
    if radius.shape != (n,) or role.shape != (n,):
        raise ValueError(f"radius and role must have shape ({n},), got {radius.shape} and {role.shape}")
    if g.n_bulk + 2 * g.n_wall != n:
        raise ValueError(f"the geometry holds {g.n_bulk} bulk and 2 x {g.n_wall} wall bubbles, the system {n}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("the positions must be finite")
    if not np.all(np.isfinite(radius) & (radius > 0)):
        raise ValueError("the radii must be finite and > 0")
    if not (np.all(role[:g.n_bulk] == 0) and np.all(role[g.n_bulk:g.n_bulk + g.n_wall] == -1)
            and np.all(role[g.n_bulk + g.n_wall:] == 1)):
        raise ValueError("the roles must be 0 for the bulk, then -1 (bottom wall), then +1 (top wall)")
    out = outside_walls(pos, g.n_bulk, g.n_wall)
    if out:
        raise ValueError(f"{out} bulk bubbles lie outside the walls")


def _concat(kept):
    steps = np.concatenate([s[0][0] for s in kept]) if kept else np.zeros(0, np.int64)
    vals = np.concatenate([s[0][1] for s in kept]) if kept else np.zeros((0, 5))
    fstep = np.concatenate([s[1][0] for s in kept]) if kept else np.zeros(0, np.int64)
    ftime = np.concatenate([s[1][1] for s in kept]) if kept else np.zeros(0)
    frames = np.concatenate([s[1][2] for s in kept]) if kept else np.zeros((0, 0, 0))
    return {"step": steps, "time": vals[:, 0], "strain": vals[:, 1], "energy": vals[:, 2],
            "stress": vals[:, 3], "pressure": vals[:, 4],
            "frame_step": fstep, "frame_time": ftime, "frames": frames}
