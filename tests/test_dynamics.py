"""Integrators against analytic relaxations, the dense contact solve, and each other."""
import math

import numpy as np
import pytest

from simcore.integrate import BlowUpError, Geometry, IntegratorSettings, Runner
from simcore.system import System, SystemParams, build_system
from simcore.minimize import equilibrate

import naive


def _custom(pos, radius, roles):
    """A System with hand-made arrays (its params are only a placeholder)."""
    return System(SystemParams(n=3), np.asarray(pos, float), np.asarray(radius, float), np.asarray(roles, np.int8))


def _runner(pos, radius, roles, L, H, nb, nw, stride=1, **kw):
    st = IntegratorSettings(**kw)
    return Runner(_custom(pos, radius, roles), st, geometry=Geometry(L, H, 2.0, nb, nw), stride=stride)


@pytest.mark.parametrize("integrator", ["trapezoid-block", "trapezoid-jacobi", "trapezoid", "adaptive", "rosenbrock",
                                        "rosenbrock3", "rkc"])
@pytest.mark.parametrize("fixed", [False, True])
def test_two_bubble_relaxation(integrator, fixed):
    # xi(t) = xi0 exp(-2 k t) for two free bubbles, exp(-k t) with one held (a wall bubble)
    R1, R2, xi0 = 1.2, 0.8, 0.05
    S = R1 + R2
    k = 1.0 / S
    L, H = 40.0, 30.0
    if fixed:
        pos = [[10.0, 10.0], [10.0 + S - xi0, 10.0], [30.0, 25.0]]  # bulk, bottom-wall partner, far top wall
        rad, roles, nb, nw, rate_exp = [R1, R2, 1.0], [0, -1, 1], 1, 1, k
    else:
        pos = [[10.0, 10.0], [10.0 + S - xi0, 10.0]]
        rad, roles, nb, nw, rate_exp = [R1, R2], [0, 0], 2, 0, 2 * k
    # the block scheme drops the coupling J_ij of the two free bubbles: a W-method of order 1,
    # so it needs a much smaller step for the same accuracy (see docs/integrators.md)
    h = 2e-6 if (integrator == "trapezoid-block" and not fixed) else 1e-3
    r = _runner(pos, rad, roles, L, H, nb, nw, stride=1000, integrator=integrator, dt=h, tol=1e-10)
    out = r.advance(until=1.0)
    sep = r.pos[1, 0] - r.pos[0, 0]
    xi = S - sep
    expected = xi0 * math.exp(-rate_exp * r.time)
    assert r.time == pytest.approx(1.0, abs=1e-12)
    assert xi == pytest.approx(expected, rel=1e-6)
    assert np.all(np.diff(out["energy"]) <= 0)


def _chain(nbeads=16, m=3, amp=1e-3, R=0.6):
    a = 1.0
    L = nbeads * a
    kappa = 2 * math.pi * m / L
    x = np.arange(nbeads) * a + amp * np.cos(kappa * np.arange(nbeads) * a)
    pos = np.column_stack([x % L, np.full(nbeads, 5.0)])
    return pos, np.full(nbeads, R), kappa, a, L


@pytest.mark.parametrize("drag,beta", [("mean-field", 1.0), ("contact", 1e-3), ("contact", 0.5)])
def test_periodic_chain_spectrum_eq5(drag, beta):
    # paper Eq. 5: omega = k (1 - cos ka) / (beta1 (1 - cos ka) + beta2 / 2);
    # mean-field: beta1 = 0, beta2 = b = 1; contact: beta1 = 1, beta2 = beta
    pos, rad, kappa, a, L = _chain()
    k = 1.0 / (2 * rad[0])
    c = 1 - math.cos(kappa * a)
    b1, b2 = (0.0, 1.0) if drag == "mean-field" else (1.0, beta)
    omega = k * c / (b1 * c + b2 / 2)
    n = pos.shape[0]
    h = 2e-3 / omega
    integ = "trapezoid"
    r = _runner(pos, rad, np.zeros(n), L, 20.0, n, 0, integrator=integ, dt=h, drag=drag, beta=beta)
    mode0 = np.sum((pos[:, 0] - np.arange(n) * a) * np.cos(kappa * np.arange(n) * a))
    r.advance(until=1.0 / omega)
    u = (r.unwrapped()[:, 0] - np.arange(n) * a)
    u -= u.mean() - (pos[:, 0] - np.arange(n) * a).mean()
    mode = np.sum(u * np.cos(kappa * np.arange(n) * a))
    assert mode / mode0 == pytest.approx(math.exp(-1.0), rel=1e-6)


@pytest.mark.parametrize("integrator,factor", [
    ("euler", lambda z: 1 - z),
    ("trapezoid-block", lambda z: (1 - z / 2) / (1 + z / 2)),
    ("trapezoid", lambda z: (1 - z / 2) / (1 + z / 2)),
])
def test_chain_mode_follows_exact_discrete_amplification(integrator, factor):
    # the chain is exactly linear, so each scheme must reproduce its own amplification factor to round-off
    pos, rad, kappa, a, L = _chain(m=2)
    k = 1.0 / (2 * rad[0])
    omega = 2 * k * (1 - math.cos(kappa * a))
    n = pos.shape[0]
    h = 0.3
    r = _runner(pos, rad, np.zeros(n), L, 20.0, n, 0, integrator=integrator, dt=h)
    mode0 = np.sum((pos[:, 0] - np.arange(n) * a) * np.cos(kappa * np.arange(n) * a))
    steps = 40
    r.advance(steps=steps)
    u = r.unwrapped()[:, 0] - np.arange(n) * a
    mode = np.sum(u * np.cos(kappa * np.arange(n) * a))
    if integrator == "trapezoid-block":
        # the block scheme keeps only the diagonal of J: amplification on this mode is
        # (1 - z/2 (1 + D_off)) / (1 + z_d/2) with z_d = 2 k h the diagonal stiffness
        zd = 2 * k * h
        expected = ((1 - zd / 2 + (zd - omega * h)) / (1 + zd / 2)) ** steps
    else:
        expected = factor(omega * h) ** steps
    assert mode / mode0 == pytest.approx(expected, rel=1e-9)


def test_contact_closure_velocities_match_dense_solve():
    s = build_system(SystemParams(n=8, phi=1.0, w=0.75, seed=5))
    equilibrate(s)
    rng = np.random.default_rng(1)
    s.pos[: s.n_bulk] += rng.normal(0, 0.02, size=(s.n_bulk, 2))
    rate, beta = 0.1, 0.05
    r = Runner(s, IntegratorSettings(integrator="euler", dt=1e-4, drag="contact", beta=beta), rate=rate)
    p0 = r.pos.copy()
    r.advance(steps=1)
    v_ref = naive.contact_velocities(p0, s.radius, s.L, s.n_bulk, s.n_wall, rate, s.H, beta)
    assert np.max(np.abs(r.vel[: s.n_bulk] - v_ref)) <= 1e-11 * np.max(np.abs(v_ref))
    # and the Euler step used exactly those velocities
    assert np.max(np.abs((r.pos[: s.n_bulk] - p0[: s.n_bulk]) - 1e-4 * r.vel[: s.n_bulk])) <= 1e-14 * np.max(np.abs(p0))


@pytest.mark.parametrize("integrator", ["euler", "trapezoid-block", "trapezoid-jacobi", "trapezoid", "adaptive",
                                        "rosenbrock", "rosenbrock3", "rkc"])
def test_energy_never_rises_at_zero_rate(integrator):
    s = build_system(SystemParams(n=8, phi=0.95, w=0.75, seed=2))
    r = Runner(s, IntegratorSettings(integrator=integrator, dt=0.05, tol=1e-5), stride=1)
    out = r.advance(steps=300)
    e = out["energy"]
    assert e[-1] < e[0]
    assert np.all(np.diff(e) <= 1e-14 * e[0])


@pytest.mark.parametrize("integrator,dt", [("euler", 0.1), ("trapezoid-jacobi", 0.1), ("euler", 0.3), ("rkc", 0.1)])
def test_a_run_ends_on_t_end_without_a_sliver_step(integrator, dt):
    """``t += dt`` rounds below t_end after t_end / dt steps; the last step is stretched to land on t_end, so no
    step of ~1e-13 follows it (no two samples a rounding apart) and a fixed step takes ceil(t_end / dt) steps."""
    s = build_system(SystemParams(n=6, phi=1.0, seed=0))
    equilibrate(s)
    r = Runner(s, IntegratorSettings(integrator=integrator, dt=dt), rate=1e-3, stride=1)
    t = r.advance(until=100.0)["time"]
    assert t[-1] == 100.0 and r.state["t"][0] == 100.0
    assert np.diff(t).min() > 0.01
    if integrator != "rkc":
        assert r.step == math.ceil(100.0 / dt - 1e-9)


def test_same_seed_same_bits_different_seed_differs():
    def run(seed):
        s = build_system(SystemParams(n=6, phi=1.0, seed=seed))
        equilibrate(s)
        r = Runner(s, IntegratorSettings(), rate=1e-3, stride=10)
        out = r.advance(steps=500)
        return s.pos.copy(), r.pos.copy(), out["energy"]

    a, b, c = run(7), run(7), run(8)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_blowup_is_reported_with_a_stable_step():
    s = build_system(SystemParams(n=6, phi=1.0, seed=1))
    equilibrate(s)
    r = Runner(s, IntegratorSettings(integrator="euler", dt=3.0, stability="off"), rate=1e-2, stride=1)
    with pytest.raises(BlowUpError) as info:
        r.advance(steps=2000)
    err = info.value
    assert err.integrator == "euler" and err.step > 0 and 0 < err.h_stable < 3.0
    assert "step" in str(err) and "largest stable step" in str(err)


def test_chunked_advance_equals_one_advance():
    s = build_system(SystemParams(n=6, phi=1.0, seed=4))
    equilibrate(s)
    a = Runner(s, IntegratorSettings(), rate=1e-3, stride=7)
    out_a = a.advance(steps=1000)
    b = Runner(s, IntegratorSettings(), rate=1e-3, stride=7, buffer=16)
    parts = [b.advance(steps=250, final=(k == 3)) for k in range(4)]
    assert np.array_equal(a.pos, b.pos)
    for key in ("step", "energy", "stress", "pressure", "strain", "time"):
        assert np.array_equal(out_a[key], np.concatenate([p[key] for p in parts])), key


@pytest.mark.parametrize("integrator,order", [("euler", 1), ("trapezoid-block", 1), ("trapezoid-jacobi", 2),
                                              ("trapezoid", 2)])
def test_convergence_order_under_shear(integrator, order):
    # global error at h and h/2 against a fine reference: the ratio is 2**order
    s = build_system(SystemParams(n=8, phi=1.0, seed=6))
    equilibrate(s)

    def final(integ, h):
        r = Runner(s, IntegratorSettings(integrator=integ, dt=h), rate=1e-3, stride=0)
        r.advance(until=4.0)
        return r.unwrapped()[: s.n_bulk]

    ref = final("trapezoid", 1e-3)
    e1 = np.max(np.abs(final(integrator, 0.08) - ref))
    e2 = np.max(np.abs(final(integrator, 0.04) - ref))
    if order == 1:
        assert e1 / e2 == pytest.approx(2.0, rel=0.25)
    else:  # at least second order (the Jacobi corrections leave an O(h^3) part on top)
        assert e1 / e2 > 3.0


@pytest.mark.parametrize("integrator", ["trapezoid", "adaptive", "rosenbrock"])
@pytest.mark.parametrize("fixed", [False, True])
def test_two_bubble_relaxation_contact_closure(integrator, fixed):
    # (beta I + Lap) v = F: two free bubbles relax at 2k / (2 + beta), one against a wall bubble at k / (1 + beta)
    R1, R2, xi0, beta = 1.2, 0.8, 0.05, 0.3
    S = R1 + R2
    k = 1.0 / S
    if fixed:
        pos = [[10.0, 10.0], [10.0 + S - xi0, 10.0], [30.0, 25.0]]
        rad, roles, nb, nw, rate_exp = [R1, R2, 1.0], [0, -1, 1], 1, 1, k / (1 + beta)
    else:
        pos = [[10.0, 10.0], [10.0 + S - xi0, 10.0]]
        rad, roles, nb, nw, rate_exp = [R1, R2], [0, 0], 2, 0, 2 * k / (2 + beta)
    r = _runner(pos, rad, roles, 40.0, 30.0, nb, nw, stride=1000, integrator=integrator, dt=1e-3, tol=1e-10,
                drag="contact", beta=beta)
    r.advance(until=1.0)
    xi = S - (r.pos[1, 0] - r.pos[0, 0])
    assert xi == pytest.approx(xi0 * math.exp(-rate_exp * r.time), rel=1e-6)


@pytest.mark.parametrize("integrator", ["euler", "trapezoid-block", "trapezoid", "adaptive", "rosenbrock"])
def test_three_dimensional_dynamics(integrator):
    s = build_system(SystemParams(n=4, phi=0.9, w=0.5, dim=3, seed=1))
    equilibrate(s)
    r = Runner(s, IntegratorSettings(integrator=integrator, dt=0.05, tol=1e-6), rate=1e-3, stride=1)
    out = r.advance(until=5.0)
    assert np.all(np.isfinite(out["energy"])) and out["strain"][-1] == pytest.approx(5e-3, rel=1e-9)
    assert out["stress"][-1] > 0  # a sheared jammed packing resists
    # zero rate: the relaxation never raises the energy
    s.pos[: s.n_bulk] += np.random.default_rng(0).normal(0, 0.05, size=(s.n_bulk, 3))
    out = Runner(s, IntegratorSettings(integrator=integrator, dt=0.05), stride=1).advance(steps=100)
    assert np.all(np.diff(out["energy"]) <= 1e-14 * out["energy"][0])
