"""The stability bound (simcore.stability), the guard and the in-run watch.

The bound is checked three ways: against the analytic Euler limit of a
diagonal stiffness, against dense matrices of the schemes' amplification
built here the obvious way, and against the steppers themselves (a relaxation
just above the bound is caught, one just below it relaxes).
"""
import math
import os

import numpy as np
import pytest
import scipy.sparse as sp

from simcore import stability
from simcore.cells import build_pairs
from simcore.minimize import equilibrate
from simcore.runner import BlowUpError, Runner, UnstableRunError
from simcore.settings import IntegratorSettings
from simcore.state import from_checkpoint, new_state
from simcore.system import SystemParams, build_system


@pytest.fixture(scope="module")
def foam():
    s = build_system(SystemParams(n=6, phi=1.0, seed=3))
    equilibrate(s)
    return s


def _matrices(s):
    p = s.params
    pi, pj = build_pairs(s.pos, s.radius, p.L, 0.3, s.role.astype(np.int8))
    return stability.bulk_matrices(s.pos, s.radius, pi, pj, p.L, p.alpha, p.n_bulk)


def test_euler_bound_of_a_diagonal_stiffness_is_two_over_the_largest_stiffness():
    K = sp.diags([0.5, 2.0, 4.0, 1.0]).tocsr()
    assert stability.euler_bound(K) == pytest.approx(0.5, rel=1e-12)
    # no coupling: the block solve is the exact implicit step of each block, stable at any h
    assert stability.largest_stable_step("trapezoid-block", K, d=2) == math.inf
    assert stability.largest_stable_step("trapezoid", K) == math.inf


def test_stiffness_matrix_is_the_hessian_of_the_energy(foam):
    """K from the pair blocks equals the finite-difference Hessian of E over the bulk coordinates."""
    from simcore.forces import energy

    s, p = foam, foam.params
    K, _ = _matrices(s)
    pi, pj = build_pairs(s.pos, s.radius, p.L, 0.3, s.role.astype(np.int8))
    d, eps = 2, 1e-5
    rng = np.random.default_rng(0)
    for _ in range(4):
        a, b = rng.integers(0, p.n_bulk * d, 2)
        def e(da, db):
            q = s.pos.copy()
            q.reshape(-1)[a] += da
            q.reshape(-1)[b] += db
            return energy(q, s.radius, pi, pj, p.L, p.alpha)
        fd = (e(eps, eps) - e(eps, -eps) - e(-eps, eps) + e(-eps, -eps)) / (4 * eps * eps)
        assert K[a, b] == pytest.approx(fd, rel=1e-4, abs=1e-6)


def _dense_amplification(K, h, scheme, sweeps=2, d=2):
    """M(h) written out with dense matrices, the slow obvious way."""
    K = K.toarray()
    n = K.shape[0]
    I = np.eye(n)
    if scheme == "euler":
        return I - h * K
    D = np.zeros_like(K)
    for i in range(0, n, d):
        D[i:i + d, i:i + d] = K[i:i + d, i:i + d]
    B = I + 0.5 * h * D
    step = np.linalg.solve(B, K)
    if scheme == "trapezoid-jacobi":
        G = -0.5 * h * np.linalg.solve(B, K - D)
        P = sum(np.linalg.matrix_power(G, k) for k in range(sweeps + 1))
        step = P @ step
    return I - h * step


@pytest.mark.parametrize("scheme", ["euler", "trapezoid-block", "trapezoid-jacobi"])
def test_bound_matches_the_dense_amplification_matrix(foam, scheme):
    K, _ = _matrices(foam)
    h = stability.linear_bound(scheme, K, sweeps=2)
    assert 0.1 < h < 10
    rho = lambda x: np.abs(np.linalg.eigvals(_dense_amplification(K, x, scheme))).max()  # noqa: E731
    assert rho(h * (1 - 2 * stability.RTOL)) <= 1 + 1e-9
    assert rho(h * (1 + 2 * stability.RTOL)) > 1 + 1e-9


@pytest.mark.parametrize("scheme,kernel", [("euler", "vector"), ("trapezoid-block", "vector"),
                                           ("trapezoid-jacobi", "vector"), ("trapezoid-jacobi", "scalar")])
def test_steppers_are_stable_below_the_bound_and_caught_above_it(foam, scheme, kernel):
    """A step strain relaxed at 0.95 of the linear bound relaxes; at 1.1 of it the watch stops the run."""
    K, _ = _matrices(foam)
    h = stability.linear_bound(scheme, K, sweeps=2)
    sheared = build_system(SystemParams(n=6, phi=1.0, seed=3))
    sheared.pos[:] = foam.pos
    sheared.pos[:, 0] += 1e-3 * (foam.pos[:, 1] - 0.5 * foam.params.H)
    ok = Runner(sheared, IntegratorSettings(integrator=scheme, dt=0.95 * h, kernel=kernel, stability="watch"), stride=1)
    out = ok.advance(steps=4000)
    assert np.all(np.diff(out["energy"]) <= 1e-12 * out["energy"][0])
    bad = Runner(sheared, IntegratorSettings(integrator=scheme, dt=1.1 * h, kernel=kernel, stability="watch"),
                 stride=1)
    with pytest.raises(BlowUpError) as info:
        bad.advance(steps=4000)
    assert isinstance(info.value, UnstableRunError)
    part = info.value.partial
    assert part["step"].size and part["step"].max() < info.value.valid_until <= info.value.step
    assert np.all(np.diff(part["energy"]) <= 0)  # what is kept is the sound, relaxing part


def test_guard_refuses_a_step_above_the_bound_before_any_step(foam):
    K, _ = _matrices(foam)
    h = stability.FRACTION["euler"] * stability.euler_bound(K)
    with pytest.raises(stability.UnstableStepError) as info:
        Runner(foam, IntegratorSettings(integrator="euler", dt=1.05 * h))
    assert f"{h:.4g}" in str(info.value) and "--dt auto" in str(info.value)
    r = Runner(foam, IntegratorSettings(integrator="euler", dt=1.05 * h, stability="auto"))
    assert float(r.state["h"][0]) == pytest.approx(stability.SAFETY * h, rel=1e-12)
    r = Runner(foam, IntegratorSettings(integrator="euler", dt=0.1, stability="auto"))
    assert float(r.state["h"][0]) == 0.1
    # the A-stable schemes have no bound
    Runner(foam, IntegratorSettings(integrator="trapezoid", dt=50.0))


def test_watch_verdict_does_not_depend_on_the_chunking(foam):
    K, _ = _matrices(foam)
    h = 1.1 * stability.euler_bound(K)
    sheared = build_system(SystemParams(n=6, phi=1.0, seed=3))
    sheared.pos[:] = foam.pos
    sheared.pos[:, 0] += 1e-3 * (foam.pos[:, 1] - 0.5 * foam.params.H)
    settings = IntegratorSettings(integrator="euler", dt=h, stability="watch")
    steps = []
    for chunk in (4000, 7):
        r = Runner(sheared, settings, stride=1)
        with pytest.raises(UnstableRunError) as info:
            for _ in range(4000 // chunk + 1):
                r.advance(steps=chunk, final=False)
        steps.append((info.value.step, info.value.valid_until))
    assert steps[0] == steps[1]


def test_steady_shear_is_not_stopped_by_the_watch(foam):
    """Slow shear through rearrangements at the default step: the watch stays silent."""
    r = Runner(foam, IntegratorSettings(), rate=1e-3, stride=100)
    r.advance(until=200.0)
    assert r.time == pytest.approx(200.0)


def test_checkpoint_of_schema_2_starts_the_watch_at_zero():
    st = new_state(0.1, 0.0)
    names = [n for n in st.dtype.names if n not in sum(map(tuple, __import__("simcore.state").state.ADDED.values()), ())]
    old = np.zeros(1, [(n, st.dtype[n]) for n in names])
    for n in names:
        old[n] = st[n]
    _, rec = from_checkpoint(2, {"state": old})
    assert rec["osc_count"][0] == 0 and rec["h"][0] == 0.1


def test_cli_refuses_an_unstable_step_and_writes_nothing(tmp_path):
    from avalanche.cli import main

    out = tmp_path / "run.h5"
    rc = main(["simulate", "steady-shear", "--n", "6", "--rate", "1e-3", "--strain", "0.01", "--integrator", "euler",
               "--dt", "5", "-o", str(out), "--quiet"])
    assert rc == 2 and not os.path.exists(out)
    rc = main(["simulate", "steady-shear", "--n", "6", "--rate", "1e-3", "--strain", "0.01", "--integrator", "euler",
               "--dt", "auto", "-o", str(out), "--quiet"])
    assert rc == 0
    from simcore.runfile import read_parameters

    attrs = read_parameters(out)
    assert attrs["stability"] == "auto" and attrs["dt_start"] == min(0.1, stability.SAFETY * attrs["stable_step"])


@pytest.mark.parametrize("scheme,alpha,rate,ratio", [
    ("trapezoid-jacobi", 2.0, 1e-3, 0.993),  # the stability map's base point (1.2 x its measured limit)
    ("trapezoid-block", 3.0, 1e-3, 0.94),    # alpha = 3: the contacts stiffen as they are compressed
    ("trapezoid-jacobi", 2.0, 0.1, 0.713),   # fast shear: contacts open and close within a step
])
def test_guard_refuses_steps_the_stability_map_saw_fail(scheme, alpha, rate, ratio):
    """Two points of benchmarks/stability_map.py (n = 10, pre-sheared to a strain of 0.01): the step at which
    the sheared packing failed there fails here too, and the guard refuses it before any step."""
    from simcore.protocols import prepare

    s, _, e_wall = prepare(SystemParams(n=10, phi=1.0, w=0.75, alpha=alpha, seed=0))
    pre = Runner(s, IntegratorSettings(integrator="trapezoid-jacobi", dt=0.05, stability="off"), rate=rate,
                 e_wall=e_wall, stride=1000)
    pre.advance(until=0.01 / rate)
    s.pos = pre.pos.copy()
    K, _ = _matrices(s)
    h = ratio * stability.linear_bound(scheme, K, sweeps=2)
    run = Runner(s, IntegratorSettings(integrator=scheme, dt=h, stability="watch"), rate=rate, e_wall=e_wall,
                 strain0=pre.strain, stride=1000)
    with pytest.raises(BlowUpError):
        run.advance(steps=2000)
    with pytest.raises(stability.UnstableStepError):
        Runner(s, IntegratorSettings(integrator=scheme, dt=h), rate=rate, e_wall=e_wall, strain0=pre.strain)
