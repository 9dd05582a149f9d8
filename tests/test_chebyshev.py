"""The error-controlled explicit stepper ``rkc`` (Runge-Kutta-Chebyshev): its polynomial, its spectral radius,
its accuracy and what it keeps between steps.

The two-bubble relaxation, the energy at zero rate, the resume and the slow-shear events are checked with
the other steppers (test_dynamics.py, test_state.py, test_rosenbrock.py).
"""
import numpy as np
import pytest
from numpy.polynomial import chebyshev as T

from simcore.forces import forces
from simcore.minimize import equilibrate
from simcore.runner import Runner
from simcore.settings import IntegratorSettings, loop_params
from simcore.stability import bulk_matrices
from simcore.steppers import chebyshev
from simcore.system import SystemParams, build_system


@pytest.fixture(scope="module")
def foam():
    s = build_system(SystemParams(n=8, phi=1.0, seed=6))
    equilibrate(s)
    return s


def _amplification(m, z):
    """``R(z)``: one step on ``y' = lambda y`` (``z = h lambda``) by the stage recursion with the module's
    coefficients."""
    cf = np.zeros((4, chebyshev.MAX_STAGES + 1))
    chebyshev.stage_coefficients(m, cf)
    d2, d1 = 0.0, cf[2, 1] * z
    for j in range(2, m + 1):
        mu, nu, mut, a = cf[:, j]
        d2, d1 = d1, mu * d1 + nu * d2 + mut * z * ((1.0 + d1) - a)
    return 1.0 + d1


def _closed_form(m, z):
    """RKC's polynomial ``a_m + b_m T_m(w0 + w1 z)`` (Sommeijer, Shampine and Verwer 1998, Eq. 2.6)."""
    w0 = 1.0 + chebyshev.EPS / m**2
    tm = T.Chebyshev.basis(m)
    d1, d2 = tm.deriv(1)(w0), tm.deriv(2)(w0)
    w1 = d1 / d2
    b = d2 / d1**2
    return 1.0 - b * tm(w0) + b * tm(w0 + w1 * z)


@pytest.mark.parametrize("m", [2, 3, 5, 12, 40, chebyshev.MAX_STAGES])
def test_the_stage_recursion_is_the_damped_chebyshev_polynomial(m):
    hi = (m * m - 1) / 1.54  # the largest h rho that takes m stages
    z = -np.linspace(0.0, hi, 801)
    r = np.array([_amplification(m, x) for x in z])
    np.testing.assert_allclose(r, _closed_form(m, z), rtol=0, atol=1e-9)
    assert np.all(np.abs(r) <= 1.0 + 1e-12)
    # second order: R(z) = exp(z) + O(z^3)
    for x in (-1e-2, -1e-3):
        assert abs(_amplification(m, x) - np.exp(x)) < 0.2 * abs(x) ** 3


def test_spectral_radius_is_the_largest_eigenvalue_with_its_margin(foam):
    s = foam
    r = Runner(s, IntegratorSettings(integrator="rkc"), rate=0.0)
    prm = loop_params(r.settings, r.geometry, 0.0, 0.0, 0, 0, True)
    sc = chebyshev.rkc_refresh(r.scheme, r.pos, r.radius, r.pi, r.pj, prm)
    rho = chebyshev.spectral_radius(sc, r.pos, r.pi, r.pj, prm)
    K, _ = bulk_matrices(r.pos, r.radius, r.pi, r.pj, s.L, s.params.alpha, s.n_bulk)
    lam = np.linalg.eigvalsh(K.toarray()).max()
    assert 0.97 * lam <= rho / chebyshev.RHO_SAFETY <= lam * (1 + 1e-9)
    # the estimate of a list starts from vel and leaves it; the next list starts from this one's vector
    assert not sc.vel.any() and np.linalg.norm(sc.pvec) == pytest.approx(1.0)
    sc.rho[:] = (0.0, 0.0, 1.0)
    assert chebyshev.current_rho(sc, r.pos, r.pi, r.pj, prm, 1) == rho  # the same list: the same bits
    sc.rho[1] = 0.0
    last = sc.pvec.copy()
    warm = chebyshev.current_rho(sc, r.pos, r.pi, r.pj, prm, 2)  # a new list: warm-started from the last vector
    assert np.array_equal(sc.vel, last)
    assert warm == pytest.approx(rho, rel=0.01)


def test_a_list_without_contacts_takes_the_radius_of_its_first_contact():
    """With no bubble touching, the stiffness is zero; the radius is that of the stiffest listed pair on touching, so
    a long step on this list still takes the stages that a contact closing during it needs."""
    s = build_system(SystemParams(n=6, phi=0.5, seed=1))
    equilibrate(s)
    r = Runner(s, IntegratorSettings(integrator="rkc"), rate=0.0)
    prm = loop_params(r.settings, r.geometry, 0.0, 0.0, 0, 0, True)
    sc = chebyshev.rkc_refresh(r.scheme, r.pos, r.radius, r.pi, r.pj, prm)
    K, _ = bulk_matrices(r.pos, r.radius, r.pi, r.pj, s.L, s.params.alpha, s.n_bulk)
    assert not K.toarray().any() and r.pi.size > 0
    S = r.radius[r.pi] + r.radius[r.pj]
    bulk = (r.pi < s.n_bulk) & (r.pj < s.n_bulk)
    wall = (r.pi < s.n_bulk) ^ (r.pj < s.n_bulk)
    first = max((2.0 / S[bulk]).max(initial=0.0), (1.0 / S[wall]).max(initial=0.0))
    assert chebyshev.spectral_radius(sc, r.pos, r.pi, r.pj, prm) == pytest.approx(chebyshev.RHO_SAFETY * first)


def test_the_kept_forces_are_the_forces_at_the_positions(foam):
    """An accepted step's last force pass is the next step's first: it must be the forces at the new positions."""
    r = Runner(foam, IntegratorSettings(integrator="rkc", tol=1e-5), rate=1e-4)
    for _ in range(4):
        r.advance(steps=3)
        f = np.zeros_like(r.pos)
        forces(r.pos, r.radius, r.pi, r.pj, foam.L, foam.params.alpha, f)
        np.testing.assert_allclose(r.scheme.f, f, rtol=0, atol=1e-14)


def test_the_kept_margin_is_the_margin_at_the_positions(foam):
    """The list margin an accepted step keeps for the next one (``cache[5]``, valid while ``cache[0] == 1``) is
    the margin at the step's end, to the bit."""
    from simcore.cells import list_margin

    r = Runner(foam, IntegratorSettings(integrator="rkc", tol=1e-5), rate=1e-3)
    kept = 0
    for _ in range(40):
        r.advance(steps=7)
        c, st = r.scheme.cache, r.state
        if c[0] == 1.0:
            kept += 1
            fresh = list_margin(r.pos, r.ref, st["strain"][0] - st["strain_ref"][0], r.geometry.H, r.settings.skin,
                                r.scheme.ycut)
            assert c[5] == fresh
    assert kept > 20


def test_bits_do_not_depend_on_the_chunking(foam):
    """The spectral radius is estimated again at each chunk's start: from the same inputs, to the same bits."""
    def run(chunks):
        r = Runner(foam, IntegratorSettings(integrator="rkc", tol=1e-5), rate=1e-4, stride=0)
        while r.step < 600:
            r.advance(steps=min(chunks, 600 - r.step))
        return r

    one, many = run(600), run(37)
    assert one.state["rebuilds"][0] > 3
    assert np.array_equal(one.pos, many.pos) and one.time == many.time
    assert one.scheme.rho[0] == many.scheme.rho[0]  # which sets the stage counts: equal bits, not nearly


def test_resume_right_after_a_list_build_gives_the_same_bits(foam):
    """A chunk may end on the step that built a list; a runner restored from that state continues on the bits of
    the one that goes on (the new list's spectral radius is estimated before the chunk ends)."""
    from simcore.state import checkpoint_fields

    r = Runner(foam, IntegratorSettings(integrator="rkc", tol=1e-5), rate=1e-3, stride=0)
    hits = 0
    while hits < 3 and r.step < 3000:
        before = r.state["rebuilds"][0]
        r.advance(steps=1)
        if r.state["rebuilds"][0] == before:
            continue
        hits += 1
        cp = checkpoint_fields(r)
        r2 = Runner(foam, IntegratorSettings(integrator="rkc", tol=1e-5), rate=1e-3, stride=0)
        r2.restore({k: cp[k] for k in cp if k != "state"}, cp["state"])
        a = r.pos.copy()
        r.advance(steps=40)
        r2.advance(steps=40)
        assert np.array_equal(r.pos, r2.pos) and r.time == r2.time
        assert r.scheme.rho[0] == r2.scheme.rho[0]  # which sets the stage counts: equal bits, not nearly
        assert not np.array_equal(a, r.pos)
    assert hits == 3


def test_error_follows_the_tolerance(foam):
    def final(**kw):
        r = Runner(foam, IntegratorSettings(**kw), rate=1e-3, stride=0)
        r.advance(until=20.0)
        return r

    ref = final(integrator="trapezoid", dt=2e-3).unwrapped()[: foam.n_bulk]
    runs = [final(integrator="rkc", tol=t) for t in (1e-5, 1e-7)]
    errs = [np.abs(r.unwrapped()[: foam.n_bulk] - ref).max() for r in runs]
    assert errs[1] < errs[0] / 10
    assert errs[0] < 1e-3 and errs[1] < 1e-5
    assert runs[0].step < 20.0 / 0.1  # fewer steps than the fixed step takes


def test_long_steps_where_the_foam_loads_elastically(foam):
    """At zero rate the steps grow to ``dt_max``; far above Euler's stability limit, still stable."""
    r = Runner(foam, IntegratorSettings(integrator="rkc", tol=1e-6, dt_max=40.0), rate=0.0, stride=1)
    out = r.advance(until=2000.0)
    h = np.diff(out["time"])
    assert h.max() == pytest.approx(40.0)
    assert np.all(np.diff(out["energy"]) <= 1e-14 * out["energy"][0])
    assert r.step < 120


def test_slow_steady_shear_takes_rkc_by_default():
    from simcore.settings import SLOW_RATE, default_integrator, default_settings

    assert default_integrator(2, "mean-field", "steady-shear", 1e-5) == "rkc"
    assert default_integrator(2, "mean-field", "steady-shear", SLOW_RATE) == "rkc"
    assert default_integrator(2, "mean-field", "steady-shear", 1e-3) == "trapezoid-jacobi"
    assert default_integrator(2, "mean-field", "steady-shear") == "trapezoid-jacobi"  # no rate: the fixed step
    assert default_integrator(3, "mean-field", "steady-shear", 1e-5) == "trapezoid"
    assert default_integrator(2, "contact", "steady-shear", 1e-5) == "trapezoid"
    st = default_settings(2, rate=1e-5)
    assert (st.integrator, st.tol) == ("rkc", 1e-4)
    # a step, or --dt auto, without a scheme asks for the fixed step
    assert default_settings(2, rate=1e-5, dt=0.05).integrator == "trapezoid-jacobi"
    assert default_settings(2, rate=1e-5, stability="auto").integrator == "trapezoid-jacobi"
    with pytest.raises(ValueError, match="2-D"):
        IntegratorSettings(integrator="rkc").check_dim(3)
    with pytest.raises(ValueError, match="mean-field"):
        IntegratorSettings(integrator="rkc", drag="contact")


def test_a_default_skin_follows_the_integrator_through_replace(tmp_path):
    """The skin left to its default is the new integrator's after ``dataclasses.replace``; a skin given stays,
    and either is recorded in the run file as a plain number."""
    import dataclasses

    import h5py

    from simcore import protocols
    from simcore.settings import DEFAULT_SKIN
    from simcore.system import SystemParams

    euler = IntegratorSettings(integrator="euler")
    assert euler.skin == DEFAULT_SKIN[None]
    assert dataclasses.replace(euler, integrator="rkc").skin == DEFAULT_SKIN["rkc"]
    assert dataclasses.replace(dataclasses.replace(euler, integrator="rkc"), integrator="euler").skin == DEFAULT_SKIN[None]
    given = IntegratorSettings(integrator="euler", skin=0.45)
    assert dataclasses.replace(given, integrator="rkc").skin == 0.45
    assert dataclasses.replace(euler, integrator="rkc", skin=0.5).skin == 0.5
    path = tmp_path / "r.h5"
    protocols.steady_shear(path, SystemParams(n=6, seed=1), dataclasses.replace(euler, integrator="rkc"), rate=1e-3,
                           strain=0.01)
    with h5py.File(path) as f:
        assert f["parameters"].attrs["skin"] == DEFAULT_SKIN["rkc"]


def test_the_vector_pass_gives_the_scalar_run_to_round_off():
    """'rkc' on the group kernels (simcore.accel.chebyshev) is the scalar stepper with its stages' forces summed in
    another order: as many steps, and times, positions and energies that agree to round-off over a sheared stretch."""
    s = build_system(SystemParams(n=12, phi=1.0, w=0.75, seed=3))
    equilibrate(s)
    runs = {}
    for kernel in ("scalar", "vector"):
        r = Runner(s, IntegratorSettings(integrator="rkc", tol=1e-5, kernel=kernel), rate=1e-4, stride=1)
        out = r.advance(until=100.0)
        runs[kernel] = (r, out)
    (rs, os_), (rv, ov) = runs["scalar"], runs["vector"]
    assert (rs.stepper, rv.stepper) == ("MFRKC", "VectorRKC")
    assert rs.step == rv.step  # the steps follow the error estimate, which differs by round-off
    np.testing.assert_allclose(ov["time"], os_["time"], rtol=1e-7)  # the step control amplifies the round-off
    assert not np.array_equal(rs.pos, rv.pos)  # another summation order
    assert np.max(np.abs(rs.pos - rv.pos)) < 1e-10  # the tolerance is 1e-5 per step
    np.testing.assert_allclose(ov["energy"], os_["energy"], rtol=1e-9)
    np.testing.assert_allclose(ov["stress"], os_["stress"], rtol=0, atol=1e-10)


def test_auto_takes_the_vector_pass_from_its_size_on():
    from simcore.settings import VECTOR_RKC_MIN_BUBBLES

    st = IntegratorSettings(integrator="rkc")
    assert not st.uses_vector_kernel(2, 2.0, VECTOR_RKC_MIN_BUBBLES - 1)
    assert st.uses_vector_kernel(2, 2.0, VECTOR_RKC_MIN_BUBBLES)
    assert IntegratorSettings(integrator="rkc", kernel="vector").uses_vector_kernel(2, 2.0, 10)
    assert not IntegratorSettings(integrator="rkc", kernel="scalar").uses_vector_kernel(2, 2.0, 10 ** 4)
    small = build_system(SystemParams(n=12, phi=1.0, seed=3))
    assert Runner(small, st, rate=1e-4).stepper == "MFRKC"
