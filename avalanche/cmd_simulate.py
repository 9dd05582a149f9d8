"""``avalanche simulate {step-strain,stress-ramp,steady-shear}``: run a protocol into a run file."""
from __future__ import annotations

import argparse
import os
import sys
import time

from simcore.settings import DEFAULT_DT, DEFAULT_TOL, INTEGRATORS, IntegratorSettings as _I, RampDrive, ShearDrive, StepDrive

from .cli import UsageError


def register(sub):
    p = sub.add_parser("simulate", help="run a protocol of the bubble model into an H5MD run file",
                       description="Build, equilibrate and run one protocol; write everything to one run file.")
    p.add_argument("protocol", nargs="?", choices=["step-strain", "stress-ramp", "steady-shear"])
    g = p.add_argument_group("system")
    g.add_argument("--n", type=int, default=12, help="bubbles per side (default 12)")
    g.add_argument("--phi", type=float, default=1.0, help="gas fraction (default 1.0)")
    g.add_argument("--w", type=float, default=0.75, help="radius distribution half-width (default 0.75)")
    g.add_argument("--dim", type=int, default=2, choices=[2, 3])
    g.add_argument("--alpha", type=float, default=2.0, help="repulsion exponent (default 2, harmonic)")
    g.add_argument("--seed", type=int, default=0)
    d = p.add_argument_group("dynamics")
    d.add_argument("--drag", default="mean-field", choices=["mean-field", "contact"])
    d.add_argument("--integrator", default=None,
                   choices=list(INTEGRATORS),
                   help="default: rosenbrock (error-controlled) for step-strain; trapezoid-jacobi (2-D mean-field) or "
                        "trapezoid for steady-shear (docs/numerics.md)")
    d.add_argument("--dt", type=_dt, default=None,
                   help="step (tau_d), or 'auto': the default step lowered to 0.8 of the scheme's stability bound "
                        "where that is smaller; default " + ", ".join(f"{v} for {k}" for k, v in DEFAULT_DT.items())
                        + "; a step above the bound is refused (docs/numerics.md)")
    d.add_argument("--tol", type=float, default=None,
                   help="local error tolerance of rosenbrock and adaptive (length units); default for rosenbrock "
                        + ", ".join(f"{v:g} for {k}" for k, v in DEFAULT_TOL.items()) + " (times |gamma|)")
    d.add_argument("--beta", type=float, default=_I.beta, help="background drag of the contact closure")
    pr = p.add_argument_group("protocol")
    pr.add_argument("--rate", type=float, default=ShearDrive.rate, help="strain rate (steady-shear)")
    pr.add_argument("--strain", type=float, default=ShearDrive.strain, help="total strain (steady-shear)")
    pr.add_argument("--gamma", type=float, default=StepDrive.gamma, help="step strain (step-strain)")
    pr.add_argument("--t-end", type=float, default=StepDrive.t_end, help="relaxation time after the step (step-strain)")
    pr.add_argument("--stress-step", type=float, default=RampDrive.stress_step, help="stress increment (stress-ramp)")
    pr.add_argument("--strain-limit", type=float, default=RampDrive.strain_limit, help="flow criterion (stress-ramp)")
    r = p.add_argument_group("recording")
    r.add_argument("--stride", type=int, default=None, help="keep every k-th step besides the extrema")
    r.add_argument("--frame-every", type=int, default=0, help="positions every k steps (0: first and last)")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", help="run file to write")
    o.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    o.add_argument("--resume", metavar="RUN", help="continue an interrupted run file to its planned end")
    o.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _dt(text):
    """``--dt``: a step in tau_d, or 'auto'."""
    if text == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a step in tau_d or 'auto', got {text!r}") from None


class Progress:
    """A one-line progress bar on stderr; silent when stderr is not a terminal."""

    def __init__(self, total, label, quiet):
        self.total, self.label = total, label
        self.enabled = not quiet and sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, done, extra=""):
        if not self.enabled:
            return
        frac = min(1.0, done / self.total) if self.total else 0.0
        el = time.perf_counter() - self.t0
        left = el / frac * (1 - frac) if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% {extra} left {left:6.0f} s ")
        sys.stderr.flush()

    def close(self):
        if self.enabled:
            sys.stderr.write("\n")




def run(args):
    from simcore import protocols
    from simcore.settings import default_settings
    from simcore.protocols import Recording
    from simcore.system import SystemParams

    if args.resume:
        if args.protocol or args.output:
            raise UsageError("--resume takes the run file alone (its parameters are read from it)")
        if not os.path.isfile(args.resume):
            raise UsageError(f"{args.resume} does not exist")
        from simcore.runfile import RunFileError, read_parameters

        try:
            attrs = read_parameters(args.resume)
        except (OSError, RunFileError) as exc:
            raise UsageError(f"cannot resume {args.resume}: {exc}") from None
        total = float(attrs.get("t_end", 0.0))
        bar = Progress(total, f"resume {attrs.get('protocol')}", args.quiet)
        t0 = time.perf_counter()
        try:
            protocols.resume(args.resume, progress=lambda r: bar(r.time, f"strain {r.strain:.4g}"))
        except RunFileError as exc:
            raise UsageError(f"cannot resume {args.resume}: {exc}") from None
        finally:
            bar.close()
        print(f"resumed {args.resume} to completion in {time.perf_counter() - t0:.1f} s")
        return 0
    if not args.protocol:
        raise UsageError("give a protocol (step-strain, stress-ramp, steady-shear) or --resume RUN")
    if not args.output:
        raise UsageError("give the run file to write with -o RUN.h5")
    out = args.output
    if os.path.exists(out) and not args.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it or --resume {out} to continue it")
    directory = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(directory) or not os.access(directory, os.W_OK):
        raise UsageError(f"cannot write {out}: directory {directory} does not exist or is not writable")
    try:  # every parameter is checked by the object that owns it, before any work
        params = SystemParams(n=args.n, phi=args.phi, w=args.w, dim=args.dim, alpha=args.alpha, seed=args.seed)
        protocol = "step-strain" if args.protocol == "step-strain" else "steady-shear"
        auto = args.dt == "auto"
        settings = default_settings(args.dim, args.drag, protocol=protocol, gamma=args.gamma, dt=None if auto else args.dt,
                                    tol=args.tol, beta=args.beta, stability="auto" if auto else "check",
                                    **({"integrator": args.integrator} if args.integrator else {}))
        settings.check_dim(args.dim)
        if args.protocol == "steady-shear":
            ShearDrive(args.rate, args.strain)
        elif args.protocol == "step-strain":
            StepDrive(args.gamma, args.t_end)
        else:
            RampDrive(args.stress_step, args.strain_limit)
        default_stride = 1000 if args.protocol == "steady-shear" else 0
        record = Recording(stride=default_stride if args.stride is None else args.stride,
                           frame_every=args.frame_every)
    except (TypeError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    t0 = time.perf_counter()
    if args.protocol == "stress-ramp":
        bar = Progress(0, "stress-ramp", args.quiet)
        run_protocol = lambda: protocols.stress_ramp(  # noqa: E731
            out, params, stress_step=args.stress_step, strain_limit=args.strain_limit, overwrite=args.overwrite,
            progress=lambda d: bar(0, f"sigma {d['sigma']:+.4g} strain {d['strain']:+.4g}"))
    else:
        shear = args.protocol == "steady-shear"
        if shear:
            bar = Progress(args.strain, args.protocol, args.quiet)
            kw = dict(rate=args.rate, strain=args.strain,
                      progress=lambda r: bar(r.strain, f"strain {r.strain:.4g} drops {r.raw_drops}"))
            fn = protocols.steady_shear
        else:
            bar = Progress(args.t_end, args.protocol, args.quiet)
            kw = dict(gamma=args.gamma, t_end=args.t_end, progress=lambda r: bar(r.time, f"t {r.time:.4g}"))
            fn = protocols.step_strain
        run_protocol = lambda: fn(out, params, settings, record=record, overwrite=args.overwrite, **kw)  # noqa: E731
    from simcore.runner import BlowUpError

    try:
        run_protocol()
    except BlowUpError as err:
        bar.close()
        if os.path.exists(out):
            raise RuntimeError(f"{err}\n{out} keeps what was recorded before step {err.valid_until}") from None
        raise
    except KeyboardInterrupt:
        bar.close()
        if args.protocol != "stress-ramp" and os.path.exists(out):
            print(f"interrupted; continue with: avalanche simulate --resume {out}", file=sys.stderr)
        raise
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    print(f"wrote {out} ({os.path.getsize(out) / 1024:.0f} KiB) in {wall:.1f} s")
    return 0
