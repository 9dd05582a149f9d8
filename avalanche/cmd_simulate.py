"""``avalanche simulate {step-strain,stress-ramp,steady-shear}``: run a protocol into a run file."""
from __future__ import annotations

import argparse
import os
import sys
import time

from simcore.settings import (DEFAULT_DT, DEFAULT_TOL, INTEGRATORS, LOCAL_STEPS_MIN_BUBBLES, SLOW_RATE, RampDrive,
                              IntegratorSettings as _I, ShearDrive, StepDrive)
from simcore.stability import SAFETY

from .cli import UsageError, check_output
from .progress import Progress


#: the defaults of the options that define a run; argparse's default is None, so that an option given can be
#: told from one left out (refused where it does not apply), and these apply afterwards
DEFAULTS = {"n": 12, "phi": 1.0, "w": 0.75, "dim": 2, "alpha": 2.0, "seed": 0, "drag": "mean-field",
            "beta": _I.beta, "rate": ShearDrive.rate, "strain": ShearDrive.strain, "gamma": StepDrive.gamma,
            "t_end": StepDrive.t_end, "stress_step": RampDrive.stress_step, "strain_limit": RampDrive.strain_limit}
SYSTEM = ("n", "phi", "w", "dim", "alpha", "seed")
#: the options of the time-loop protocols (the stress ramp relaxes each stress level by its own overdamped
#: steps, simcore.stress.RampSettings, and stores every static point)
TIME_LOOP = ("drag", "integrator", "dt", "tol", "beta", "local_steps", "stride", "frame_every")
#: protocol -> the options that only it takes
OWN = {"steady-shear": ("rate", "strain"), "step-strain": ("gamma", "t_end"),
       "stress-ramp": ("stress_step", "strain_limit")}


def _d(key):
    return f"default {DEFAULTS[key]:g}"


def register(sub):
    p = sub.add_parser("simulate", help="run a protocol of the bubble model into an H5MD run file",
                       description="Build, equilibrate and run one protocol; write everything to one run file.")
    p.add_argument("protocol", nargs="?", choices=["step-strain", "stress-ramp", "steady-shear"])
    g = p.add_argument_group("system")
    g.add_argument("--n", type=int, help=f"bubbles per side ({_d('n')})")
    g.add_argument("--phi", type=float, help=f"gas fraction ({_d('phi')})")
    g.add_argument("--w", type=float, help=f"radius distribution half-width ({_d('w')})")
    g.add_argument("--dim", type=int, choices=[2, 3], help=f"dimension ({_d('dim')})")
    g.add_argument("--alpha", type=float, help=f"repulsion exponent ({_d('alpha')}, harmonic)")
    g.add_argument("--seed", type=int, help=f"seed of the radii ({_d('seed')})")
    d = p.add_argument_group("dynamics (steady-shear, step-strain)")
    d.add_argument("--drag", choices=["mean-field", "contact"], help="drag closure (default mean-field)")
    d.add_argument("--integrator", default=None,
                   choices=list(INTEGRATORS),
                   help="default: rosenbrock3 (2-D mean-field) or rosenbrock for step-strain; for steady-shear, "
                        f"rkc (error-controlled) at --rate <= {SLOW_RATE:g} and trapezoid-jacobi above in 2-D "
                        "mean-field, trapezoid otherwise (docs/numerics.md)")
    d.add_argument("--dt", type=_dt, default=None,
                   help=f"step (tau_d), or 'auto': the default step lowered to {SAFETY:g} of the scheme's stability bound "
                        "where that is smaller; default " + ", ".join(f"{v} for {k}" for k, v in DEFAULT_DT.items())
                        + "; a step above the bound is refused (docs/numerics.md)")
    d.add_argument("--tol", type=float, default=None,
                   help="local error tolerance of the error-controlled schemes (rosenbrock, rosenbrock3, rkc, adaptive; "
                        "length units); default for rosenbrock, rosenbrock3 and rkc "
                        + ", ".join(f"{v:g} for {k}" for k, v in DEFAULT_TOL.items()) + " (times |gamma|)")
    d.add_argument("--beta", type=float, help=f"background drag of the contact closure ({_d('beta')})")
    d.add_argument("--local-steps", action=argparse.BooleanOptionalAction, default=None,
                   help="rkc only: short substeps for the few rearranging bubbles, the long step for the rest "
                        "(docs/numerics.md, 'Local substeps'); default: local steps for a steady shear of "
                        f"{LOCAL_STEPS_MIN_BUBBLES} or more bulk bubbles (24 x 24) without --frame-every, one global "
                        "step otherwise")
    pr = p.add_argument_group("protocol")
    pr.add_argument("--rate", type=float, help=f"strain rate (steady-shear; {_d('rate')})")
    pr.add_argument("--strain", type=float, help=f"total strain (steady-shear; {_d('strain')})")
    pr.add_argument("--gamma", type=float, help=f"step strain (step-strain; {_d('gamma')})")
    pr.add_argument("--t-end", type=float, help=f"relaxation time after the step (step-strain; {_d('t_end')})")
    pr.add_argument("--stress-step", type=float, help=f"stress increment (stress-ramp; {_d('stress_step')})")
    pr.add_argument("--strain-limit", type=float, help=f"flow criterion (stress-ramp; {_d('strain_limit')})")
    r = p.add_argument_group("recording (steady-shear, step-strain)")
    r.add_argument("--stride", type=int, default=None,
                   help="keep every k-th step besides the extrema (default 1000 for steady-shear, 0 for step-strain)")
    r.add_argument("--frame-every", type=int, default=None, help="positions every k steps (default 0: first and last)")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", help="run file to write")
    o.add_argument("--overwrite", action="store_true",
                   help="replace an existing output file (once the new run has its first checkpoint)")
    o.add_argument("--resume", metavar="RUN", help="continue an interrupted run file to its planned end")
    o.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _flags(keys):
    return ", ".join("--" + k.replace("_", "-") for k in keys)


def _check_applicable(args):
    """Refuse options given that the run does not use; then fill in the defaults of those left out."""
    given = [k for k in (*SYSTEM, *TIME_LOOP, *DEFAULTS) if getattr(args, k, None) is not None]
    given = list(dict.fromkeys(given))
    if args.resume:
        fixed = given + (["overwrite"] if args.overwrite else [])
        if fixed:
            raise UsageError(f"{_flags(fixed)} cannot be combined with --resume: a resumed run keeps the "
                             f"parameters stored in {args.resume} (only --quiet applies)")
        return
    foreign = [k for k in given if any(k in own for p, own in OWN.items() if p != args.protocol)]
    if foreign:
        owners = sorted({p for k in foreign for p, own in OWN.items() if k in own})
        raise UsageError(f"{_flags(foreign)} {'does' if len(foreign) == 1 else 'do'} not apply to "
                         f"{args.protocol} (only to {' and '.join(owners)})")
    if args.protocol == "stress-ramp":
        loop = [k for k in given if k in TIME_LOOP]
        if loop:
            raise UsageError(f"{_flags(loop)} {'does' if len(loop) == 1 else 'do'} not apply to stress-ramp "
                             "(only to steady-shear and step-strain: the ramp relaxes each stress level by its own overdamped "
                             "steps, not the time loop)")
    args.given = given  # what the user set, before the defaults fill in the rest
    for k, v in DEFAULTS.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    if args.frame_every is None:
        args.frame_every = 0


def _dt(text):
    """``--dt``: a step in tau_d, or 'auto'."""
    if text == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a step in tau_d or 'auto', got {text!r}") from None


def run(args):
    _check_applicable(args)
    if args.resume:
        return _resume(args)
    if not args.protocol:
        raise UsageError("give a protocol (step-strain, stress-ramp, steady-shear) or --resume RUN")
    if not args.output:
        raise UsageError("give the run file to write with -o RUN.h5")
    out = args.output
    if os.path.exists(out) and not args.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it or --resume {out} to continue it")
    check_output(out, "run file")
    params, settings, record = _inputs(args)
    before = _identity(out)
    t0 = time.perf_counter()
    try:
        if args.protocol == "stress-ramp":
            _ramp(args, params)
        else:
            _time_loop(args, params, settings, record)
    except BaseException as exc:  # noqa: B902 -- an interrupt may arrive wrapped in numba's SystemError
        return _failed(exc, out, published=_identity(out) != before)
    print(f"wrote {out} ({os.path.getsize(out) / 1024:.0f} KiB) in {time.perf_counter() - t0:.1f} s")
    if args.protocol == "stress-ramp":
        _print_yield(out)
    return 0


def _inputs(args):
    """The run's parameters, settings and recording rule, each checked by the object that owns it."""
    from simcore.protocols import Recording
    from simcore.settings import default_settings, unused
    from simcore.system import SystemParams

    try:
        params = SystemParams(n=args.n, phi=args.phi, w=args.w, dim=args.dim, alpha=args.alpha, seed=args.seed)
        if args.protocol == "stress-ramp":
            RampDrive(args.stress_step, args.strain_limit)
            return params, None, None
        step = args.protocol == "step-strain"
        StepDrive(args.gamma, args.t_end) if step else ShearDrive(args.rate, args.strain)  # before the settings use them
        auto = args.dt == "auto"
        settings = default_settings(args.dim, args.drag, protocol=args.protocol, gamma=args.gamma if step else None,
                                    rate=None if step else (ShearDrive.rate if args.rate is None else args.rate),
                                    dt=None if auto else args.dt, tol=args.tol, beta=args.beta,
                                    stability="auto" if auto else "check",
                                    **({"integrator": args.integrator} if args.integrator else {}),
                                    local_steps=args.local_steps, bubbles=params.n_bulk,
                                    frames=bool(args.frame_every))
        settings.check_dim(args.dim)
        idle = unused(settings, args.given)  # a tol is refused by default_settings; beta and local_steps here
        if "beta" in idle:
            raise ValueError(f"--beta does not apply to drag {settings.drag!r} (only to --drag contact)")
        if "local_steps" in idle:
            raise ValueError(f"--no-local-steps does not apply to integrator {settings.integrator!r} (only to rkc)")
        if settings.local_steps and args.frame_every:
            raise ValueError("--local-steps does not combine with --frame-every (the samples within a step count "
                             "as steps); --no-local-steps takes one global step")
        stride = args.stride if args.stride is not None else (0 if step else 1000)
        return params, settings, Recording(stride=stride, frame_every=args.frame_every)
    except (TypeError, ValueError) as exc:
        raise UsageError(str(exc)) from None


def _identity(path):
    """What tells the file at ``path`` from another one put there later (None when there is none)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return st.st_dev, st.st_ino, st.st_mtime_ns


def _time_loop(args, params, settings, record):
    from simcore import protocols

    if args.protocol == "steady-shear":
        bar = Progress(args.strain, args.protocol, args.quiet)
        kw = dict(rate=args.rate, strain=args.strain,
                  progress=lambda r: bar(r.strain, f"strain {r.strain:.4g} drops {r.raw_drops}"))
        fn = protocols.steady_shear
    else:
        bar = Progress(args.t_end, args.protocol, args.quiet)
        kw = dict(gamma=args.gamma, t_end=args.t_end, progress=lambda r: bar(r.time, f"t {r.time:.4g}"))
        fn = protocols.step_strain
    try:
        fn(args.output, params, settings, record=record, overwrite=args.overwrite, **kw)
    finally:
        bar.close()


def _ramp(args, params):
    """The stress ramp, written beside the output and moved onto it at its end (it has no checkpoints)."""
    from simcore import protocols, runfile

    bar = Progress(0, "stress-ramp", args.quiet)
    staged = runfile.staging_path(args.output)
    try:
        protocols.stress_ramp(staged, params, stress_step=args.stress_step, strain_limit=args.strain_limit,
                              overwrite=True, progress=lambda d: bar(0, f"point {d['points']}, sigma "
                                                                        f"{d['sigma']:+.4g}, strain {d['strain']:+.4g}"))
        os.replace(staged, args.output)
    finally:
        bar.close()
        runfile.discard_staged(staged)


def _print_yield(path):
    """The yield-stress brackets of a finished ramp, one line per branch."""
    from simcore.runfile import read_parameters

    attrs = read_parameters(path)
    for key in ("positive", "negative"):
        lo, hi = attrs.get(f"yield_stress_{key}_low"), attrs.get(f"yield_stress_{key}_high")
        if lo is None:
            print(f"yield stress, {key} branch: not reached within the ramp's points")
        else:
            print(f"yield stress, {key} branch: between {lo:.4g} and {hi:.4g} F0 "
                  f"({attrs.get(f'yield_stress_{key}_stop')})")


def _failed(exc, out, published):
    """Report a run that stopped: an interrupt (exit 130) or a blow-up (re-raised with what the file keeps)."""
    from simcore.interrupt import is_interrupt
    from simcore.runner import BlowUpError

    kept = f"{out} is unchanged" if os.path.exists(out) else f"no {out} was written"
    if is_interrupt(exc):
        if published and os.path.exists(out):
            print(f"interrupted; continue with: avalanche simulate --resume {out}", file=sys.stderr)
        else:
            print(f"interrupted before the run's first checkpoint; {kept}", file=sys.stderr)
        return 130
    if isinstance(exc, BlowUpError):
        if published:
            raise RuntimeError(f"{exc}\n{out} keeps what was recorded before step {exc.valid_until}") from None
        raise RuntimeError(f"{exc}\n{kept}") from None
    raise exc


def _resume(args):
    from simcore import protocols
    from simcore.interrupt import is_interrupt
    from simcore.runfile import RunFileError, is_hdf5, read_parameters

    if args.protocol or args.output:
        raise UsageError("--resume takes the run file alone (its parameters are read from it)")
    if not os.path.isfile(args.resume):
        raise UsageError(f"{args.resume} does not exist")
    if not is_hdf5(args.resume):
        raise UsageError(f"cannot resume {args.resume}: not an HDF5 file; expected a bubble-model run file (.h5)")
    try:
        attrs = read_parameters(args.resume)
    except (OSError, RunFileError) as exc:
        raise UsageError(f"cannot resume {args.resume}: {exc}") from None
    bar = Progress(float(attrs.get("t_end", 0.0)), f"resume {attrs.get('protocol')}", args.quiet)
    t0 = time.perf_counter()
    try:
        protocols.resume(args.resume, progress=lambda r: bar(r.time, f"strain {r.strain:.4g}"))
    except RunFileError as exc:
        raise UsageError(f"cannot resume {args.resume}: {exc}") from None
    except BaseException as exc:  # noqa: B902 -- an interrupt may arrive wrapped in numba's SystemError
        if not is_interrupt(exc):
            raise
        bar.close()
        print(f"interrupted; continue with: avalanche simulate --resume {args.resume}", file=sys.stderr)
        return 130
    finally:
        bar.close()
    print(f"resumed {args.resume} to completion in {time.perf_counter() - t0:.1f} s")
    return 0
