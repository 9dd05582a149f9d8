"""The error-controlled stepper ``rosenbrock`` (ROS2 with PI control): accuracy against references.

Analytic checks (two-bubble relaxation, the energy at zero rate, 3-D) are in
test_dynamics.py with the other steppers; here: the error follows the
tolerance, both forms (2-D mean-field, general) agree, the stiff tracking of a
moving wall is exact, and slow shear keeps every rearrangement the fixed step sees.
"""
import numpy as np
import pytest

from simcore.minimize import equilibrate
from simcore.runner import Runner
from simcore.settings import IntegratorSettings
from simcore.system import SystemParams, build_system


@pytest.fixture(scope="module")
def foam():
    s = build_system(SystemParams(n=8, phi=1.0, seed=6))
    equilibrate(s)
    return s


def _final(s, rate, until, **kw):
    r = Runner(s, IntegratorSettings(**kw), rate=rate, stride=0)
    r.advance(until=until)
    return r


@pytest.mark.parametrize("integrator", ["rosenbrock", "rosenbrock3"])
def test_error_follows_the_tolerance(foam, integrator):
    ref = _final(foam, 1e-3, 20.0, integrator="trapezoid", dt=2e-3).unwrapped()[: foam.n_bulk]
    errs = [np.abs(_final(foam, 1e-3, 20.0, integrator=integrator, tol=t).unwrapped()[: foam.n_bulk] - ref).max()
            for t in (1e-5, 1e-7)]
    assert errs[1] < errs[0] / 10
    assert errs[0] < 1e-3 and errs[1] < 1e-5


def test_ros34pw2_is_third_order():
    """The ROS34PW2 tableau (transformed here from the published one) on a stiff non-autonomous test
    problem at fixed steps: the error falls by 2^3 per halving, to within the pre-asymptotic spread."""
    from simcore.steppers.rosenbrock import A3, ALPHA3, C3, G3, GAMMA3, M3
    from scipy.integrate import solve_ivp

    lam = np.array([1.0, 50.0])
    f = lambda t, y: -lam * (y - np.cos(t)) + np.array([0.1 * y[1] ** 2, 0.0])  # noqa: E731

    def run(h):
        t, y = 0.0, np.array([1.0, 0.5])
        for _ in range(int(round(1.0 / h))):
            W = np.eye(2) - G3 * h * np.array([[-lam[0], 0.2 * y[1]], [0.0, -lam[1]]])
            u = []
            for i in range(4):
                yi = y + sum(A3[i][j] * u[j] for j in range(i))
                rhs = G3 * h * f(t + ALPHA3[i] * h, yi) + G3 * sum(C3[i][j] * u[j] for j in range(i)) \
                    + G3 * GAMMA3[i] * h * h * (-lam * np.sin(t))
                u.append(np.linalg.solve(W, rhs))
            y = y + sum(M3[i] * u[i] for i in range(4))
            t += h
        return y

    ref = solve_ivp(f, (0, 1), [1.0, 0.5], method="Radau", rtol=1e-13, atol=1e-14).y[:, -1]
    e = [np.abs(run(h) - ref).max() for h in (0.02, 0.01, 0.005)]
    assert e[0] / e[1] > 6.5 and e[1] / e[2] > 7.0


def test_mean_field_form_matches_the_general_form(foam):
    """The 2-D mean-field stepper (MFROS2, scalar pass) and the general one (ROS2, any drag) at the contact
    drag's mean-field limit are the same scheme: equal to within the tolerance."""
    a = _final(foam, 1e-3, 10.0, integrator="rosenbrock", tol=1e-8)
    assert a.stepper == "MFROS2"
    from simcore.steppers import rosenbrock
    b = Runner(foam, IntegratorSettings(integrator="rosenbrock", tol=1e-8), rate=1e-3, stride=0)
    b.scheme = rosenbrock.new(*b.pos.shape, b.pi.size, foam.n_bulk, b.vel, b.drprev, b.radius)
    b.advance(until=10.0)
    assert b.stepper == "ROS2"
    assert np.abs(a.unwrapped() - b.unwrapped()).max() < 1e-6


def test_quasistatic_loading_takes_long_steps(foam):
    """Between rearrangements a stiff packing tracks the walls: with the walls' forcing term the step is exact
    for that motion, so the steps grow to dt_max."""
    r = _final(foam, 1e-6, 500.0, integrator="rosenbrock", tol=1e-6, dt_max=50.0)
    assert r.step < 40


def _drops(e, floor):
    """Sizes of the decreasing runs of ``e`` larger than ``floor``."""
    d = np.sign(np.diff(e))
    out, start = [], None
    for k, v in enumerate(d):
        if v < 0 and start is None:
            start = k
        if v > 0 and start is not None:
            out.append(e[start] - e[k])
            start = None
    out = np.array(out)
    return out[out > floor]


@pytest.mark.parametrize("integrator,tol", [("rosenbrock", 1e-4), ("rosenbrock3", 1e-5), ("rkc", 1e-4)])
def test_slow_shear_keeps_every_rearrangement(foam, integrator, tol):
    """Every energy drop the fixed step sees (above round-off) is seen, with its size to 2 %."""
    def series(**kw):
        r = Runner(foam, IntegratorSettings(**kw), rate=1e-4, stride=0)
        return r, r.advance(until=1e4)["energy"]

    _, e_fixed = series(integrator="trapezoid-jacobi", dt=0.1)
    r, e_ros = series(integrator=integrator, tol=tol)
    a, b = _drops(e_fixed, 1e-4), _drops(e_ros, 1e-4)
    assert a.size >= 3 and a.size == b.size
    np.testing.assert_allclose(b, a, rtol=0.02)
    assert r.step < 100001 / 5


@pytest.mark.parametrize("integrator", ["rosenbrock", "rkc"])
def test_every_step_ends_inside_its_list(foam, integrator):
    """The step control keeps every stage inside what the half-skin rule leaves of the list and rebuilds it when the
    next step would not fit: after each step the margin is not negative and every contact is a listed pair."""
    from simcore.cells import list_margin

    r = Runner(foam, IntegratorSettings(integrator=integrator, tol=1e-4), rate=1e-3, stride=0)
    ycut = 2.0 * r.radius.max() + r.settings.skin
    tight = np.inf
    while r.step < 800:
        r.advance(steps=1)
        st = r.state[0]
        margin = list_margin(r.pos, r.ref, st["strain"] - st["strain_ref"], r.geometry.H, r.settings.skin, ycut)
        assert margin >= 0.0, r.step
        tight = min(tight, margin)
        listed = set(zip(r.pi.tolist(), r.pj.tolist()))
        d = r.pos[:, None, :] - r.pos[None, :, :]
        d[..., 0] -= foam.L * np.round(d[..., 0] / foam.L)
        touch = np.argwhere(np.triu(np.hypot(d[..., 0], d[..., 1]) < r.radius[:, None] + r.radius[None, :], 1))
        bulk = foam.n_bulk
        assert all((i, j) in listed for i, j in touch.tolist() if i < bulk or j < bulk), r.step
    assert r.state["rebuilds"][0] > 5 and tight < 0.05 * r.settings.skin  # lists were used to their end


@pytest.mark.parametrize("integrator", ["rosenbrock", "rkc"])
def test_a_step_moves_no_bubble_beyond_the_margin_left(foam, integrator):
    """A list with 0.01 left of its margin: a bubble pushed 0.05 off its place relaxes by at most that much in the
    next step, where the quarter-skin limit alone would let it move 0.05."""
    r = Runner(foam, IntegratorSettings(integrator=integrator, tol=1e-3, dt=10.0), rate=0.0, stride=0)
    r.pos[0, 1] += 0.05
    r.ref[1, 0] = r.pos[1, 0] - (0.5 * r.settings.skin - 0.01)  # bubble 1 "moved" all but 0.01 of the margin
    before, builds = r.pos.copy(), r.state["rebuilds"][0]
    r.advance(steps=1)
    d = (r.pos - before)[: foam.n_bulk]
    d[:, 0] -= foam.L * np.round(d[:, 0] / foam.L)  # a rebuild wraps the positions
    moves = np.hypot(*d.T)
    assert 1e-3 < moves.max() <= 0.01
    assert r.state["rebuilds"][0] == builds + 1  # after the step: what is left would hold the next one back


@pytest.mark.parametrize("integrator", ["rosenbrock", "rkc"])
def test_steps_limited_by_the_list_stay_positive(integrator):
    """Where the error allows long steps and the moves do not (fast shear, a loose tolerance), the steps are
    shortened to fit the list, never to zero or below, and the run reaches its end."""
    s = build_system(SystemParams(n=10, phi=1.0, seed=2))
    equilibrate(s)
    r = Runner(s, IntegratorSettings(integrator=integrator, tol=1e-1), rate=1e-3, stride=1)
    out = r.advance(until=200.0)
    t = np.asarray(out["time"])
    assert r.time == 200.0 and np.all(np.diff(t) > 0.0)
    assert r.state["rebuilds"][0] > 3


@pytest.mark.parametrize("integrator", ["rosenbrock", "rkc"])
def test_bits_do_not_depend_on_where_the_buffers_fill(foam, integrator):
    """A full buffer ends a call of the time loop; a rebuild the step asked for must still happen on that step."""
    def run(buffer):
        r = Runner(foam, IntegratorSettings(integrator=integrator, tol=1e-5), rate=1e-3, stride=1, buffer=buffer)
        r.advance(steps=1500)
        return r

    big, small = run(65536), run(7)
    assert big.state["rebuilds"][0] > 10
    assert np.array_equal(big.pos, small.pos) and big.time == small.time
    assert big.state["rebuilds"][0] == small.state["rebuilds"][0]


def test_step_strain_takes_the_longest_step_of_its_protocol(foam):
    """At rate 0 the default longest step is DEFAULT_DT_MAX['step-strain']: a relaxation to t = 1e4 takes
    fewer steps than under the shear cap and ends on the same stress and energy."""
    from simcore.settings import DEFAULT_DT_MAX, default_settings

    st = default_settings(2, protocol="step-strain")
    assert st.integrator == "rosenbrock3" and st.dt_max == DEFAULT_DT_MAX["step-strain"] == 1000.0
    assert default_settings(2, rate=1e-3, integrator="rosenbrock").dt_max == DEFAULT_DT_MAX["steady-shear"] == 50.0
    assert default_settings(2, protocol="step-strain", dt_max=7.0).dt_max == 7.0
    s = build_system(SystemParams(n=8, phi=1.0, seed=6))
    equilibrate(s)
    s.pos[:, 0] += 1e-3 * (s.pos[:, 1] - 0.5 * s.H)
    ends = []
    for dt_max in (DEFAULT_DT_MAX["steady-shear"], st.dt_max):
        r = Runner(s, IntegratorSettings(integrator="rosenbrock3", tol=st.tol, dt=1e-3, dt_max=dt_max), stride=0)
        out = r.advance(until=1e4)
        ends.append((r.step, out["stress"][-1], out["energy"][-1]))
    (k50, sig50, e50), (k, sig, e) = ends
    assert k < 0.8 * k50
    assert sig == pytest.approx(sig50, rel=1e-4) and e == pytest.approx(e50, rel=1e-9)
