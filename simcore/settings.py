"""How a run integrates Eq. 3: validated settings, their defaults, and the parameters the time loop reads.

:class:`IntegratorSettings` is the one place where the integrator's
user-facing parameters are checked and where their defaults are decided; the
command line and the protocols pass them through.  :func:`loop_params` turns
the settings, the geometry and the drive of one run into :class:`LoopParams`,
a named tuple that numba types field by field, so the time loop reads
``prm.rate``, never a numbered slot.
"""
from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

#: the schemes (each a stepper of :mod:`simcore.steppers`)
INTEGRATORS = ("euler", "trapezoid-block", "trapezoid-jacobi", "trapezoid", "adaptive", "rosenbrock", "rosenbrock3", "rkc")
#: the drag closures of Eq. 3 (docs/model.md "Equation of motion")
CLOSURES = ("mean-field", "contact")
#: how the 2-D mean-field harmonic steps evaluate their forces
KERNELS = ("auto", "vector", "scalar")
#: the fixed-step schemes with a stability limit (simcore.stability; the others are A-stable)
BOUNDED_INTEGRATORS = ("euler", "trapezoid-block", "trapezoid-jacobi")
#: the error-controlled schemes: their steps stop at each time of a recording grid (a step-strain
#: relaxation is sampled where the fixed step samples it), the fixed steps keep theirs
ADAPTIVE_INTEGRATORS = ("adaptive", "rosenbrock", "rosenbrock3", "rkc")
#: what the stability guard does with a fixed step (simcore.stability.Guard): refuse one above the
#: bound, take ``min(dt, SAFETY * bound)``, only watch the run for an instability, or nothing
STABILITY_MODES = ("check", "auto", "watch", "off")
#: the integrators with a vector stepper (2-D, mean-field, alpha = 2); 'auto' takes it for the fixed-step ones at
#: every size (benchmarks/results/step.csv), for 'rkc' from VECTOR_RKC_MIN_BUBBLES on
VECTOR_INTEGRATORS = ("euler", "trapezoid-block", "trapezoid-jacobi", "rkc")
#: 'rkc' with ``kernel='auto'`` takes the vector pass from this many bubbles on: below it the scalar pass, which takes
#: each pair once, is as fast or less than a tenth slower (benchmarks/results/rkc_kernels.csv), and a run would
#: compile the vector stepper for that
VECTOR_RKC_MIN_BUBBLES = 400
#: the step size of each protocol when none is given (tau_d): relaxations resolve t = 0.01 on their
#: log grid, shear runs are limited by accuracy (docs/integrators.md)
DEFAULT_DT = {"steady-shear": 0.1, "step-strain": 0.01}
#: the longest step of the error-controlled schemes (``dt_max``) per protocol when none is given: under shear
#: 50 tau_d; at rate 0 (step strain) nothing drives the foam once it has relaxed and the output grid cuts the
#: steps anyway, so 1000 tau_d (a tenth of the default relaxation, docs/numerics.md "Step strain")
DEFAULT_DT_MAX = {"steady-shear": 50.0, "step-strain": 1000.0}
#: steady shear by 'rkc' takes local substeps (``local_steps=True``) by default from this many bulk bubbles on
#: (24 x 24): the smallest measured size at which it takes less wall time than one global step on every packing
#: and at both tolerances of benchmarks/results/local_steps_sizes.csv; at 20 x 20 and 21 x 21 the two are even
#: (local_steps_sizes_n20_21.csv), below them one global step is faster (docs/numerics.md, "Local substeps")
LOCAL_STEPS_MIN_BUBBLES = 528


def check_count(name, value, low=0, high=None):
    """``value`` as an int, or a ValueError naming ``name`` (an integer, not a bool, in ``[low, high]``)."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= low \
        and (high is None or value <= high)
    if not ok:
        bound = f"in [{low}, {high}]" if high is not None else f">= {low}"
        raise ValueError(f"{name} must be an integer {bound}, got {value!r}")
    return int(value)


def check_positive(name, value, allow_zero=False):
    """``value`` as a float, or a ValueError naming ``name`` (finite, > 0, or >= 0 with ``allow_zero``)."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
        and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ValueError(f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return float(value)


#: the Verlet skin (length units) of each integrator when none is given (``None``: the others).  The
#: error-controlled steppers rebuild the list when a step would leave its margin, and each build of
#: 'rkc' also estimates the spectral radius, so a wider skin, with more pairs in each force pass,
#: pays there (benchmarks/results/skin_rkc.csv)
DEFAULT_SKIN = {None: 0.3, "rkc": 0.6}


class _DefaultSkin(float):
    """A skin taken from :data:`DEFAULT_SKIN`, not given: ``dataclasses.replace`` hands it back to
    ``__init__``, which takes the default of the new integrator instead of keeping the old one's."""


@dataclasses.dataclass(frozen=True)
class IntegratorSettings:
    """How Eq. 3 is integrated.

    The field defaults are the fixed-step ``trapezoid-jacobi`` at ``dt = 0.1``;
    what the command line, the protocols and the sweeps take when no settings
    are given is :func:`default_settings` (per protocol: :func:`default_integrator`).

    Parameters
    ----------
    integrator : {'euler', 'trapezoid-block', 'trapezoid-jacobi', 'trapezoid', 'adaptive', 'rosenbrock',
                  'rosenbrock3', 'rkc'}
    dt : float
        Step size (tau_d); the first step of the error-controlled schemes (``ADAPTIVE_INTEGRATORS``).
    tol : float
        Local error tolerance of the error-controlled schemes (length units, max over bubbles).
    dt_max : float
        Largest step the error-controlled schemes may take (:func:`default_settings` takes the protocol's
        :data:`DEFAULT_DT_MAX`).
    drag : {'mean-field', 'contact'}
    beta : float
        Background drag of the contact closure (Eq. 4's beta2 / b), > 0.
    skin : float
        Verlet skin (length units); default :data:`DEFAULT_SKIN` of the integrator (a skin left to its default
        follows the integrator through ``dataclasses.replace``; one given stays).
    cg_tol, cg_maxit : float, int
        Relative residual and iteration cap of the sparse solves.
    sweeps : int
        Block-Jacobi corrections of 'trapezoid-jacobi' (1 gives second order).
    kernel : {'auto', 'vector', 'scalar'}
        How the forces are evaluated for 2-D, mean-field, harmonic (alpha = 2)
        runs with 'euler', 'trapezoid-block', 'trapezoid-jacobi' or 'rkc': 'vector'
        uses the vector steppers of :mod:`simcore.accel`; 'scalar' the
        one-sweep scalar pass ``steppers.meanfield.mf_pass_2d`` (same physics;
        other summation order, no fused multiply-adds); 'auto' (default) the
        vector one (``VECTOR_INTEGRATORS``).  'rkc' takes the vector pass for its
        stages where the group kernels apply (a box wide enough for fixed periodic
        images) and, with 'auto', from :data:`VECTOR_RKC_MIN_BUBBLES` bubbles on; the
        scalar one elsewhere.
        Other scenes have one kernel and ignore this.
    stability : {'check', 'auto', 'watch', 'off'}
        The guard of the fixed-step schemes (:class:`simcore.stability.Guard`):
        'check' (default) refuses a ``dt`` above the scheme's stability bound
        before any step and stops a run whose bound falls below its step;
        'auto' takes ``min(dt, 0.9 limit)`` and lowers the step when the bound
        falls (the command line's ``--dt auto``).  Both, and 'watch' alone,
        run the time loop's detector of a numerical instability
        (:func:`simcore.stability.unstable`); 'off' checks nothing.
    local_steps : bool
        'rkc' only: True takes short substeps for the few bubbles that rearrange while the rest of the foam
        takes the long step (:mod:`simcore.steppers.localsteps`, ``docs/numerics.md``); False: one global
        step.  The dataclass's default is False; :func:`default_settings` takes True for a steady shear of
        :data:`LOCAL_STEPS_MIN_BUBBLES` or more bulk bubbles (:func:`default_local_steps`).
    allow_deep_overlaps : bool
        False (default): a pair overlapping by more than
        ``forces.MAX_RELATIVE_OVERLAP`` of ``R_i + R_j`` stops the run as a
        blow-up.  True: only non-finite positions do; for fast shear
        (``rate tau_d >~ 0.1``), where the drag pushes bubbles through each
        other and the deformation becomes affine (paper Sec. VI A).
    """

    integrator: str = "trapezoid-jacobi"
    dt: float = DEFAULT_DT["steady-shear"]
    tol: float = 1e-6
    dt_max: float = DEFAULT_DT_MAX["steady-shear"]
    drag: str = "mean-field"
    beta: float = 1e-3
    skin: float | None = None
    cg_tol: float = 1e-13
    cg_maxit: int = 2000
    sweeps: int = 2
    kernel: str = "auto"
    stability: str = "check"
    allow_deep_overlaps: bool = False
    local_steps: bool = False

    def __post_init__(self):
        if (self.skin is None or isinstance(self.skin, _DefaultSkin)) and self.integrator in INTEGRATORS:
            object.__setattr__(self, "skin", _DefaultSkin(DEFAULT_SKIN.get(self.integrator, DEFAULT_SKIN[None])))
        for name, allowed in (("stability", STABILITY_MODES), ("kernel", KERNELS), ("integrator", INTEGRATORS), ("drag", CLOSURES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {sorted(allowed)}, got {getattr(self, name)!r}")
        if self.drag == "contact" and self.integrator in ("trapezoid-block", "trapezoid-jacobi", "rosenbrock3", "rkc"):
            raise ValueError(f"{self.integrator} is defined for the mean-field drag only; "
                             "with the contact drag use the integrator 'trapezoid' (full sparse Jacobian), 'euler', "
                             "'adaptive' or 'rosenbrock'")
        if not isinstance(self.local_steps, (bool, np.bool_)):
            raise ValueError(f"local_steps must be True or False, got {self.local_steps!r}")
        object.__setattr__(self, "local_steps", bool(self.local_steps))  # a run file's numpy bool too
        if self.local_steps and self.integrator != "rkc":
            raise ValueError(f"local_steps applies to the integrator 'rkc' only, not {self.integrator!r}")
        check_count("sweeps", self.sweeps, 0, 20)
        check_count("cg_maxit", self.cg_maxit, 1, 10**7)
        for name in ("dt", "tol", "dt_max", "skin", "cg_tol", "beta"):
            check_positive(name, getattr(self, name))
        if self.integrator in ADAPTIVE_INTEGRATORS and self.dt > self.dt_max:
            raise ValueError(f"dt (the first step of {self.integrator}, {self.dt:g}) must not exceed dt_max ({self.dt_max:g})")

    def check_dim(self, dim: int):
        """Refuse the schemes that have no stepper in ``dim`` dimensions."""
        if self.integrator in ("trapezoid-jacobi", "rosenbrock3", "rkc") and dim != 2:
            raise ValueError(f"{self.integrator} is implemented in 2-D; use 'trapezoid' or 'rosenbrock' in 3-D")

    def uses_vector_kernel(self, dim: int, alpha: float, n: int | None = None) -> bool:
        """Whether this run asks for the vector steppers (:mod:`simcore.accel`); ``n``: the bubbles (``rkc`` asks
        from :data:`VECTOR_RKC_MIN_BUBBLES` on, or with ``kernel='vector'``, and still takes its scalar stepper
        where the group kernels do not apply: :func:`simcore.runner.vector_scheme`)."""
        if not (dim == 2 and self.drag == "mean-field" and alpha == 2.0 and self.integrator in VECTOR_INTEGRATORS):
            return False
        if self.integrator == "rkc" and self.kernel == "auto" and n is not None and n < VECTOR_RKC_MIN_BUBBLES:
            return False
        return self.kernel in ("auto", "vector")


#: the local error tolerance of 'rosenbrock', 'rosenbrock3' and 'rkc' when none is given: length units for steady shear; for a
#: step strain, per unit of the step (the displacements of the relaxation scale with it)
DEFAULT_TOL = {"steady-shear": 1e-4, "step-strain": 1e-4}

#: the schemes that take :data:`DEFAULT_TOL` when no tolerance is given
TOLERANCE_INTEGRATORS = ("rosenbrock", "rosenbrock3", "rkc")


#: steady shear at this rate or slower takes the error-controlled 'rkc' by default (2-D mean-field): its
#: steps are long where the foam loads elastically, which is most of the strain at slow rates
#: (docs/numerics.md, "Which scheme where")
SLOW_RATE = 1e-4


def default_integrator(dim: int, drag: str, protocol: str, rate: float | None = None) -> str:
    """The recommended scheme of a scene (docs/numerics.md, "Which scheme where").

    Step strain: the error-controlled steps, which grow with the relaxation:
    'rosenbrock3' (third order) in 2-D mean-field, 'rosenbrock' otherwise.
    Steady shear in 2-D mean-field: 'rkc' (explicit, error-controlled) at
    ``rate <= SLOW_RATE``, the fixed step 'trapezoid-jacobi' at faster rates
    and when no rate is given (benchmarks/results/slow_shear_rkc*.csv);
    'trapezoid' otherwise.
    """
    if protocol == "step-strain":
        return "rosenbrock3" if (dim == 2 and drag == "mean-field") else "rosenbrock"
    if not (dim == 2 and drag == "mean-field"):
        return "trapezoid"
    return "rkc" if rate is not None and rate <= SLOW_RATE else "trapezoid-jacobi"


def default_local_steps(integrator: str, protocol: str, bubbles: int | None, frames: bool = False) -> bool:
    """Whether a scene takes local substeps by default: 'rkc' in a steady shear of at least
    :data:`LOCAL_STEPS_MIN_BUBBLES` bulk bubbles (``bubbles``; None: not known, one global step) that stores no
    frames between its first and last (``frames``: local steps do not combine with them)."""
    return (integrator == "rkc" and protocol == "steady-shear" and bubbles is not None
            and bubbles >= LOCAL_STEPS_MIN_BUBBLES and not frames)


def unused(settings: IntegratorSettings, given) -> list[str]:
    """Which of the settings named in ``given`` (those a user set) ``settings`` does not use: ``tol`` and
    ``dt_max`` outside the error-controlled schemes, ``beta`` outside the contact drag, ``local_steps``
    outside 'rkc'."""
    idle = _idle(settings)
    return [k for k in given if idle.get(k, False)]


def _idle(settings: IntegratorSettings) -> dict:
    """The settings that ``settings`` leaves unused: the error control's outside the error-controlled schemes,
    ``beta`` outside the contact drag, ``local_steps`` outside 'rkc'."""
    fixed = settings.integrator not in ADAPTIVE_INTEGRATORS
    return {"tol": fixed, "dt_max": fixed, "beta": settings.drag != "contact", "local_steps": settings.integrator != "rkc"}


def run_attributes(settings: IntegratorSettings) -> dict:
    """The time loop's settings as a run file records them: those the run uses, so ``tolerance`` and
    ``dt_max`` only for the error-controlled schemes and ``beta`` only for the contact drag (a file
    without them resumes with the defaults, which it does not use)."""
    idle = _idle(settings)
    d = dict(drag=settings.drag, integrator=settings.integrator, dt=settings.dt, tolerance=settings.tol,
             dt_max=settings.dt_max, beta=settings.beta, skin=settings.skin, sweeps=settings.sweeps,
             kernel=settings.kernel, stability=settings.stability, allow_deep_overlaps=settings.allow_deep_overlaps,
             local_steps=settings.local_steps)
    return {k: v for k, v in d.items() if not idle.get("tol" if k == "tolerance" else k, False)}


def default_settings(dim: int = 2, drag: str = "mean-field", protocol: str = "steady-shear", gamma: float | None = None,
                     rate: float | None = None, bubbles: int | None = None, frames: bool = False,
                     **kw) -> IntegratorSettings:
    """The recommended settings for a scene: :func:`default_integrator` (for a shear at ``rate``) unless
    ``integrator`` is given.

    A steady shear given a ``dt`` (or ``stability='auto'``) and no
    ``integrator`` takes the fixed step, whatever its rate.  The step (the
    first step of the error-controlled schemes) is the protocol's
    :data:`DEFAULT_DT` unless ``dt`` is given, their longest step its
    :data:`DEFAULT_DT_MAX` unless ``dt_max`` is given; the tolerance of
    'rosenbrock', 'rosenbrock3' and 'rkc' is :data:`DEFAULT_TOL` (times ``|gamma|``, default
    ``StepDrive.gamma``, for a step strain) unless ``tol`` is given; ``local_steps`` is
    :func:`default_local_steps` of the scene's ``bubbles`` (its bulk bubbles) and ``frames`` (whether it
    stores frames between its first and last) unless ``local_steps`` is given (None: by that rule).
    """
    if protocol not in DEFAULT_DT:
        raise ValueError(f"protocol must be one of {sorted(DEFAULT_DT)}, got {protocol!r}")
    if protocol == "steady-shear" and (kw.get("dt") is not None or kw.get("stability") == "auto"):
        rate = None  # a step (or --dt auto) without a scheme asks for the fixed step
    if kw.get("dt") is None:
        kw["dt"] = DEFAULT_DT[protocol]
    if kw.get("dt_max") is None:
        kw["dt_max"] = DEFAULT_DT_MAX[protocol]
    name = kw.pop("integrator", None) or default_integrator(dim, drag, protocol, rate)
    given = ["tol"] if kw.get("tol") is not None else []
    if not given:
        kw.pop("tol", None)
        if name in TOLERANCE_INTEGRATORS:
            step = abs(StepDrive.gamma if gamma is None else gamma) if protocol == "step-strain" else 1.0
            kw["tol"] = DEFAULT_TOL[protocol] * step
    if kw.get("local_steps") is None:
        kw["local_steps"] = default_local_steps(name, protocol, bubbles, frames)
    settings = IntegratorSettings(**{"integrator": name, "drag": drag, **kw})
    if unused(settings, given):
        raise ValueError(f"tol does not apply to integrator {name!r} (only to the error-controlled schemes: "
                         f"{', '.join(ADAPTIVE_INTEGRATORS)})")
    return settings


#: what the time loop reads of a run's settings, geometry and drive (one numba-typed record)
LoopParams = collections.namedtuple("LoopParams", [
    "L", "H", "alpha", "skin", "rate", "beta", "tol", "hmax", "t_end", "e_wall", "cgtol",  # float64
    "nb", "nw", "step_end", "stride", "frame_every", "cgmax", "sweeps",  # int64
    "contact", "final", "extrema", "watch", "land", "deep"])  # bool


def loop_params(settings: IntegratorSettings, geometry, rate: float, e_wall: float, stride: int, frame_every: int,
                extrema: bool, step_end: int = 0, t_end: float = math.inf, final: bool = True) -> LoopParams:
    """The :class:`LoopParams` of one call of the time loop (types fixed, so one compilation serves all)."""
    g = geometry
    return LoopParams(float(g.L), float(g.H), float(g.alpha), float(settings.skin), float(rate), float(settings.beta),
                      float(settings.tol), float(settings.dt_max), float(t_end), float(e_wall), float(settings.cg_tol),
                      int(g.n_bulk), int(g.n_wall), int(step_end), int(stride), int(frame_every),
                      int(settings.cg_maxit), int(settings.sweeps if settings.integrator == "trapezoid-jacobi" else 0),
                      settings.drag == "contact", bool(final), bool(extrema), watches(settings),
                      settings.integrator in ADAPTIVE_INTEGRATORS, bool(settings.allow_deep_overlaps))


def watches(settings: IntegratorSettings) -> bool:
    """Whether the time loop watches this run for a numerical instability (fixed steps, guard not 'off')."""
    return settings.stability != "off" and settings.integrator in BOUNDED_INTEGRATORS


@dataclasses.dataclass(frozen=True)
class ShearDrive:
    """Steady shear: walls at ``+-rate H / 2`` up to a total ``strain`` (paper Sec. VI)."""

    rate: float = 1e-5
    strain: float = 1.0

    def __post_init__(self):
        check_positive("rate", self.rate)
        check_positive("strain", self.strain)


@dataclasses.dataclass(frozen=True)
class StepDrive:
    """Step strain: an affine step ``gamma`` (non-zero, either sign), then relaxation up to ``t_end`` (Sec. IV)."""

    gamma: float = 1e-5
    t_end: float = 1e4

    def __post_init__(self):
        if not (isinstance(self.gamma, (int, float)) and math.isfinite(self.gamma) and self.gamma != 0):
            raise ValueError(f"gamma must be a finite non-zero strain, got {self.gamma!r}")
        check_positive("t_end", self.t_end)


@dataclasses.dataclass(frozen=True)
class RampDrive:
    """Stress ramp: the wall stress raised by ``stress_step`` until the strain passes ``strain_limit`` (Sec. V)."""

    stress_step: float = 2e-4
    strain_limit: float = 10.0
    max_points: int = 2000

    def __post_init__(self):
        check_positive("stress_step", self.stress_step)
        check_positive("strain_limit", self.strain_limit)
        if not (isinstance(self.max_points, (int, np.integer)) and self.max_points > 0):
            raise ValueError(f"max_points must be a positive integer, got {self.max_points!r}")
