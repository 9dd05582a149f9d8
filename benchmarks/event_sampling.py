"""How finely the energy must be sampled for the event statistics: one fixed-step series, thinned.

A slow shear (rate 1e-5, phi = 1, w = 0.75, seed 0) of each ``--sizes`` runs once with the fixed step
(``trapezoid-jacobi``, dt 0.1) recording every step (``stride=1``, no extremum rule).  That series is then
thinned to every ``k``-th step for each ``--strides`` ``k`` (a sampling interval of ``0.1 k tau_d``), as a
run whose steps were ``0.1 k`` long would record it, and the events of each thinned series (the same
:func:`avalanche.events.detect_events` as every other benchmark) are compared with those of the whole
series: their number, mean and median of ``dE/E_b`` and a two-sample KS test.  A stepper that records the
energy more coarsely than the interval where these statistics start to move loses or merges events,
however accurate its positions are (``docs/numerics.md``, "Sampling the energy").

    python benchmarks/event_sampling.py                          # 12 x 12 and 30 x 30, strain 2
    python benchmarks/event_sampling.py --sizes 30 --strides 1 5 10 20 30

Writes ``benchmarks/results/event_sampling.csv`` (the CPU model on its first line).
"""
from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # this checkout's packages, not an installed copy
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402

from avalanche.events import detect_events  # noqa: E402
from bench_step import cpu_model  # noqa: E402
from simcore.minimize import equilibrate  # noqa: E402
from simcore.protocols import wall_energy  # noqa: E402
from simcore.runner import Runner  # noqa: E402
from simcore.settings import IntegratorSettings  # noqa: E402
from simcore.system import SystemParams, build_system  # noqa: E402

RATE, DT = 1e-5, 0.1


def full_series(n, strain, seed):
    """Every step of one fixed-step slow shear of an ``n`` x ``n`` packing, as the recorder's columns."""
    s = build_system(SystemParams(n=n, phi=1.0, w=0.75, seed=seed))
    equilibrate(s)
    r = Runner(s, IntegratorSettings(integrator="trapezoid-jacobi", dt=DT), rate=RATE, e_wall=wall_energy(s),
               stride=1, extrema=False)
    out = r.advance(until=strain / RATE)
    return {k: np.asarray(out[k]) for k in ("time", "energy", "strain", "stress", "step")}


def sizes_of(series, n, k):
    """The ``dE/E_b`` of the events of ``series`` thinned to every ``k``-th sample (the last one kept)."""
    idx = np.arange(0, series["time"].size, k)
    if idx[-1] != series["time"].size - 1:
        idx = np.append(idx, series["time"].size - 1)
    return detect_events({c: v[idx] for c, v in series.items()}, n=n)["x"].to_numpy()


def main(argv=None):
    import pandas as pd
    from scipy.stats import ks_2samp

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[12, 30])
    ap.add_argument("--strain", type=float, default=2.0)
    ap.add_argument("--strides", type=int, nargs="+", default=[1, 3, 5, 10, 20, 30, 100])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--output", default=os.path.join(HERE, "results", "event_sampling.csv"))
    args = ap.parse_args(argv)
    rows = []
    for n in args.sizes:
        series = full_series(n, args.strain, args.seed)
        ref = sizes_of(series, n, 1)
        for k in args.strides:
            x = sizes_of(series, n, k)
            rows.append(dict(n=n, stride=k, interval_tau=k * DT, N_e=x.size, N_e_full=ref.size,
                             mean=float(np.mean(x)), mean_full=float(np.mean(ref)), median=float(np.median(x)),
                             median_full=float(np.median(ref)), ks_p=float(ks_2samp(x, ref).pvalue)))
            print(rows[-1], flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as fh:
        fh.write(f"# CPU: {cpu_model()}; trapezoid-jacobi dt {DT}, rate {RATE:g}, strain {args.strain:g}, "
                 f"seed {args.seed}; every step recorded, thinned to every stride-th\n")
        pd.DataFrame(rows).to_csv(fh, index=False)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
