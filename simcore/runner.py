"""The owner of a run's state: picks the stepper, holds the buffers, calls the time loop chunk by chunk."""
from __future__ import annotations

import dataclasses
import math
import os
import sys

import numpy as np

from . import config
from .cells import build_pairs
from .forces import MAX_RELATIVE_OVERLAP, forces_and_stiffness
from .loop import BLOWUP, BUFFER_FULL, SOLVER_FAILED, run_loop
from .recorder import new_buffers
from .settings import IntegratorSettings, check_positive, loop_params
from .state import new_state


class BlowUpError(RuntimeError):
    """The integration produced NaN/inf or an impossible overlap.

    Attributes ``step``, ``time``, ``integrator``, ``h`` and ``h_stable`` name
    where it happened and a step size that the stiffness allows.
    """

    def __init__(self, step, time, integrator, h, h_stable, reason):
        self.step, self.time, self.integrator, self.h, self.h_stable = step, time, integrator, h, h_stable
        super().__init__(f"{reason} at step {step} (t = {time:.6g} tau_d) with integrator '{integrator}' "
                         f"and h = {h:.3g}; a step of h <= {h_stable:.3g} is stable for this packing")


def stable_step(pos, radius, pi, pj, L, alpha):
    """Largest explicit-Euler step the stiffness allows, ``2 / lambda_max``.

    ``lambda_max`` is bounded by Gershgorin: ``max_i 2 sum_j ||K_ij||_1``.
    """
    n, d = pos.shape
    kb = np.zeros((pi.size, d, d))
    c = np.zeros(pi.size, np.bool_)
    forces_and_stiffness(pos, radius, pi, pj, L, alpha, np.zeros((n, d)), kb, c)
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


def scalar_scheme(settings, n, d, nb, m, vel, drprev):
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
    from .steppers import implicit
    return implicit.new(integ == "adaptive", n, d, m, vel, drprev)


def vector_scheme(settings, geometry, radius):
    """The vector stepper of ``settings`` (``simcore.accel.steppers``): group kernels where they apply."""
    from .accel import GROUP_MIN_BUBBLES, steppers
    from .accel.bubblepass import fixed_images_valid

    integ = settings.integrator
    if integ == "trapezoid-jacobi" and settings.sweeps == 0:
        integ = "trapezoid-block"  # the same block solve without corrections
    n, skin = radius.size, settings.skin
    rmax = float(radius.max())
    grouped = fixed_images_valid(geometry.L, rmax, skin) and n >= GROUP_MIN_BUBBLES[integ]
    return steppers.new(integ, grouped, n, geometry.n_bulk, 2.0 * rmax + skin)


_VECTOR_FAILED = []  # the reason, once the vector backend failed to compile in this process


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
    """

    def __init__(self, system, settings: IntegratorSettings, rate: float = 0.0, e_wall: float = 0.0,
                 strain0: float = 0.0, stride: int = 0, frame_every: int = 0, grid=None,
                 buffer: int = 65536, frame_buffer: int = 64, geometry: Geometry | None = None,
                 extrema: bool = True):
        self.rate = check_positive("rate", rate, allow_zero=True)
        self.geometry = p = geometry or Geometry.of(system)
        self.system, self.settings = system, settings
        self.pos = np.ascontiguousarray(system.pos, dtype=np.float64).copy()
        n, d = self.pos.shape
        settings.check_dim(d)
        self.radius = system.radius
        self.group = system.role.astype(np.int8)
        self.image = np.zeros((n, d), np.int64)
        self.ref = self.pos.copy()
        self.pi, self.pj = build_pairs(self.pos, self.radius, p.L, settings.skin, self.group)
        self.vel = np.zeros((n, d))
        self.drprev = np.zeros((n, d))
        self.e_wall, self.stride, self.frame_every, self.extrema = float(e_wall), int(stride), int(frame_every), extrema
        self.state = new_state(settings.dt, strain0)
        self.grid = np.zeros(0) if grid is None else np.asarray(grid, np.float64)
        self.buffers = new_buffers(n, d, buffer, frame_buffer, bool(frame_every))
        self.vector = settings.uses_vector_kernel(d, p.alpha) and not _VECTOR_FAILED
        self._new_scheme()

    def _new_scheme(self):
        n, d = self.pos.shape
        if self.vector:
            try:
                from .accel.steppers import run_loop_vector

                with config.compiling("the vector stepper's tables"):
                    self.scheme = vector_scheme(self.settings, self.geometry, self.radius)
                self.posb = np.empty((n, d))
                self._loop = run_loop_vector
                return
            except Exception as exc:  # the vector backend failing on an llvmlite it was not written for
                self._fall_back(exc)
        self.scheme = scalar_scheme(self.settings, n, d, self.geometry.n_bulk, self.pi.size, self.vel, self.drprev)
        self.posb = np.empty((0, d))
        self._loop = run_loop

    def _fall_back(self, exc):
        """Leave the vector backend after ``exc``, a failure to import or compile it (else re-raise)."""
        if not (self.vector and _compile_failure(exc)):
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
        prm = loop_params(self.settings, self.geometry, self.rate, self.e_wall, self.stride, self.frame_every,
                          self.extrema, step_end=self.step + steps if steps is not None else np.iinfo(np.int64).max,
                          t_end=until if until is not None else math.inf, final=final)
        kept = []
        buf = self.buffers
        while True:
            status = self._chunk(prm)
            m, k = int(buf.counts[0]), int(buf.counts[1])
            samples = (buf.rec_step[:m].copy(), buf.rec_val[:m].copy())
            frames = (buf.frame_step[:k].copy(), buf.frame_time[:k].copy(), buf.frames[:k].copy())
            buf.counts[:] = 0
            if on_chunk is not None:
                on_chunk(samples, frames)
            else:
                kept.append((samples, frames))
            if status == BUFFER_FULL:
                continue
            if status in (BLOWUP, SOLVER_FAILED):
                raise self._blowup(status, kept if on_chunk is None else None)
            break
        return _concat(kept) if on_chunk is None else None

    def _chunk(self, prm):
        """One call of the time loop (the first one in a process may compile it; see :func:`config.compiling`)."""
        try:
            with config.compiling(f"the {self.stepper} time loop"):
                status, self.pi, self.pj, self.scheme = self._loop(
                    self.pos, self.posb, self.image, self.ref, self.radius, self.group, self.pi, self.pj, prm,
                    self.state, self.grid, self.buffers, self.scheme)
            return status
        except Exception as exc:
            self._fall_back(exc)  # re-raises anything but a vector compile failure
        self._new_scheme()
        return self._chunk(prm)

    def _blowup(self, status, kept):
        p = self.geometry
        reason = "non-finite positions or an overlap beyond %g (R_i + R_j)" % MAX_RELATIVE_OVERLAP \
            if status == BLOWUP else "the sparse solve did not converge"
        h_st = stable_step(self.pos, self.radius, self.pi, self.pj, p.L, p.alpha)
        err = BlowUpError(self.step, self.time, self.settings.integrator, float(self.state["h"][0]), h_st, reason)
        # what was recorded before the failing step travels with the error, so nothing is lost
        err.partial = _concat(kept) if kept is not None else None
        return err


def _concat(kept):
    steps = np.concatenate([s[0][0] for s in kept]) if kept else np.zeros(0, np.int64)
    vals = np.concatenate([s[0][1] for s in kept]) if kept else np.zeros((0, 5))
    fstep = np.concatenate([s[1][0] for s in kept]) if kept else np.zeros(0, np.int64)
    ftime = np.concatenate([s[1][1] for s in kept]) if kept else np.zeros(0)
    frames = np.concatenate([s[1][2] for s in kept]) if kept else np.zeros((0, 0, 0))
    return {"step": steps, "time": vals[:, 0], "strain": vals[:, 1], "energy": vals[:, 2],
            "stress": vals[:, 3], "pressure": vals[:, 4],
            "frame_step": fstep, "frame_time": ftime, "frames": frames}
