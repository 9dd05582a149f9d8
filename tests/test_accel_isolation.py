"""The vector backend (simcore.accel) is imported only when selected, and a failure to compile it is survived.

Each check runs in a fresh process: what a process imports, and what it compiles with an empty numba cache,
is the point.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")

SCALAR_RUN = """
import json, sys
from simcore.integrate import IntegratorSettings, Runner
from simcore.system import SystemParams, build_system
dim, drag, integ, kernel = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
s = build_system(SystemParams(n=4, phi=1.0, seed=0, dim=int(dim)))
r = Runner(s, IntegratorSettings(integrator=integ, drag=drag, kernel=kernel), rate=1e-3, stride=1)
r.advance(steps=3)
print(json.dumps([r.stepper, sorted(m for m in sys.modules if m.startswith("simcore.accel"))]))
"""

BROKEN_IR = """
import json, sys
from llvmlite.ir import instructions
def _new(cls, *args, **kw):  # an llvmlite whose GEPInstr cannot be made by hand, as the vector IR does
    if not args and not kw:
        raise AttributeError("GEPInstr internals changed")
    return object.__new__(cls)
instructions.GEPInstr.__new__ = staticmethod(_new)
from simcore.integrate import IntegratorSettings, Runner
from simcore.system import SystemParams, build_system
s = build_system(SystemParams(n=10, phi=1.0, seed=0))
r = Runner(s, IntegratorSettings(integrator="trapezoid-block"), rate=1e-3, stride=1)
out = r.advance(steps=5)
print(json.dumps([r.stepper, out["energy"].tolist()]))
"""


def _python(code, *args, env=None):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""), **(env or {}))
    out = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        pytest.fail(out.stderr[-3000:])
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


@pytest.mark.parametrize("dim,drag,integ,kernel,stepper", [
    ("2", "mean-field", "trapezoid-jacobi", "scalar", "MFBlock"),
    ("2", "mean-field", "rkc", "auto", "MFRKC"),  # below settings.VECTOR_RKC_MIN_BUBBLES
    ("2", "contact", "trapezoid", "auto", "Trapezoid"),
    ("3", "mean-field", "euler", "auto", "Explicit")])
def test_scalar_paths_never_import_the_vector_backend(dim, drag, integ, kernel, stepper):
    (name, mods), _ = _python(SCALAR_RUN, dim, drag, integ, kernel)
    assert name == stepper
    assert mods == []


def test_vector_path_imports_it():
    (name, mods), _ = _python(SCALAR_RUN, "2", "mean-field", "trapezoid-jacobi", "auto")
    assert name == "VectorRows" and "simcore.accel.steppers" in mods


def test_a_vector_backend_that_fails_to_compile_falls_back_to_the_scalar_stepper(tmp_path):
    (name, energy), err = _python(BROKEN_IR, env={"NUMBA_CACHE_DIR": str(tmp_path)})
    assert name == "MFBlock"
    assert err.count("vector kernels failed to compile") == 1
    assert len(energy) == 6 and np.all(np.isfinite(energy))
