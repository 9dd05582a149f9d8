"""Fingerprints of short runs for a bit-for-bit comparison of two checkouts.

``python benchmarks/bits.py OUT.npz`` runs a short steady shear for every
integrator, both kernels, both drag laws and 3-D, with the checkout whose
``simcore`` is first on ``sys.path``, and stores each run's full series and
final frame.  ``python benchmarks/bits.py --compare A.npz B.npz`` reports, per
case, whether the two are identical to the last bit (``--only rosenbrock``: those cases only).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile

import h5py
import numpy as np

#: (name, SystemParams keywords, IntegratorSettings keywords, rate, strain)
CASES = [
    (f"{integ}-{kernel}-n{n}", dict(n=n, seed=3), dict(integrator=integ, kernel=kernel), 1e-3, 0.05)
    for integ in ("euler", "trapezoid-block", "trapezoid-jacobi") for kernel in ("vector", "scalar")
    for n in (4, 6, 12)
] + [
    ("trapezoid-n8", dict(n=8, seed=3), dict(integrator="trapezoid"), 1e-3, 0.02),
    ("adaptive-n8", dict(n=8, seed=3), dict(integrator="adaptive", tol=1e-5), 1e-3, 0.05),
    ("euler-alpha2.5-n8", dict(n=8, seed=3, alpha=2.5), dict(integrator="euler"), 1e-3, 0.05),
    ("jacobi-alpha2.5-n8", dict(n=8, seed=3, alpha=2.5), dict(integrator="trapezoid-jacobi"), 1e-3, 0.05),
    ("euler-contact-n8", dict(n=8, seed=3), dict(integrator="euler", drag="contact", dt=0.05), 1e-3, 0.02),
    ("trapezoid-contact-n8", dict(n=8, seed=3), dict(integrator="trapezoid", drag="contact"), 1e-3, 0.02),
    ("adaptive-contact-n8", dict(n=8, seed=3), dict(integrator="adaptive", drag="contact", tol=1e-5), 1e-3, 0.02),
    ("euler-3d-n4", dict(n=4, seed=3, dim=3), dict(integrator="euler"), 1e-3, 0.02),
    ("block-3d-n4", dict(n=4, seed=3, dim=3), dict(integrator="trapezoid-block"), 1e-3, 0.02),
    ("trapezoid-3d-n4", dict(n=4, seed=3, dim=3), dict(integrator="trapezoid"), 1e-3, 0.02),
    ("rosenbrock-n12", dict(n=12, seed=3), dict(integrator="rosenbrock", tol=1e-5), 1e-4, 0.05),
    ("rosenbrock3-n12", dict(n=12, seed=3), dict(integrator="rosenbrock3", tol=1e-6), 1e-4, 0.05),
    ("rosenbrock-contact-n8", dict(n=8, seed=3), dict(integrator="rosenbrock", drag="contact", tol=1e-5), 1e-3, 0.02),
    ("rkc-n12", dict(n=12, seed=3), dict(integrator="rkc", tol=1e-4, skin=0.6), 1e-4, 0.05),
    ("rkc-n30", dict(n=30, seed=3), dict(integrator="rkc", tol=1e-4, skin=0.6), 1e-4, 0.01),
    ("rkc-local-n12", dict(n=12, seed=3), dict(integrator="rkc", tol=1e-5, local_steps=True), 1e-4, 0.05),
    ("rkc-local-n30", dict(n=30, seed=3), dict(integrator="rkc", tol=1e-4, local_steps=True), 1e-4, 0.02),
]


def fingerprint(out, only=None):
    from simcore.integrate import IntegratorSettings
    from simcore.protocols import Recording, steady_shear
    from simcore.system import SystemParams

    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, sp, st, rate, strain in CASES:
            if only and only not in name:
                continue
            path = os.path.join(tmp, name + ".h5")
            steady_shear(path, SystemParams(**sp), IntegratorSettings(**st), rate=rate, strain=strain,
                         record=Recording(stride=1))
            with h5py.File(path, "r") as f:
                for obs in ("elastic_energy", "shear_stress", "pressure", "strain"):
                    res[f"{name}/{obs}"] = f[f"observables/{obs}/value"][...]
                res[f"{name}/step"] = f["observables/elastic_energy/step"][...]
                res[f"{name}/frame"] = f["particles/bubbles/position/value"][-1]
            print(name, res[f"{name}/step"].size, "samples", flush=True)
    np.savez(out, **res)


def compare(a, b):
    """Per case held by either file: identical, different, or held by one file only (counted as a mismatch)."""
    A, B = np.load(a), np.load(b)

    def held(f, name):
        return sorted(k for k in f.files if k.startswith(name + "/"))

    bad = 0
    cases = [name for name, *_ in CASES if held(A, name) or held(B, name)]
    for name in cases:
        ka, kb = held(A, name), held(B, name)
        if not ka or not kb:
            verdict = f"only in {a if ka else b}"
        else:
            same = ka == kb and all(A[k].shape == B[k].shape and np.array_equal(A[k].view(np.uint8), B[k].view(np.uint8))
                                    for k in ka)
            verdict = "identical" if same else "DIFFERENT"
        bad += verdict != "identical"
        print(f"{name:28s} {verdict}")
    print(f"{len(cases) - bad} of {len(cases)} cases identical to the last bit")
    return bad


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--compare", action="store_true")
    ap.add_argument("--only", help="run only the cases whose name contains this")
    a = ap.parse_args()
    sys.exit(1 if compare(*a.files) else 0) if a.compare else fingerprint(a.files[0], a.only)
