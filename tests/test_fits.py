"""Maximum-likelihood fits: special functions, samplers, estimators, tests, coverage."""
from __future__ import annotations

import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy import integrate, stats

from avalanche.fits import (
    Fit, fit_exponential, fit_powerlaw, fit_powerlaw_xmin, fit_truncated_powerlaw,
    ks_distance, log_upper_gamma, nested_lr_test, powerlaw_cdf, sample_exponential,
    sample_powerlaw, sample_truncated_powerlaw, truncated_powerlaw_cdf,
    truncated_powerlaw_logpdf, upper_gamma, vuong_test,
)

S_VALUES = [3.5, 1.0, 0.3, 1e-9, 0.0, -1e-9, -0.3, -1.0, -1.0 + 1e-7, -2.0, -2.6, -5.0]
Z_VALUES = [1e-10, 1e-6, 1e-3, 0.2, 0.999, 1.0, 2.5, 20.0, 400.0]


def _quad_upper_gamma(s, z):
    # t = z e^u: Gamma(s, z) = z^s e^-z int_0^inf exp(s u - z (e^u - 1)) du, smooth for quad;
    # beyond u_max the integrand is below e^-700 of its peak
    f = lambda u: math.exp(s * u - z * math.expm1(u))  # noqa: E731
    u_peak = max(0.0, math.log(max(s, 1e-300) / z)) if s > 0 else 0.0
    u_max = math.log1p((700.0 + abs(s) * 50.0) / z) + u_peak
    pts = [u_peak] if 0 < u_peak < u_max else None
    val, _ = integrate.quad(f, 0.0, u_max, epsabs=0, epsrel=1e-13, limit=400, points=pts)
    return s * math.log(z) - z + math.log(val)


@pytest.mark.parametrize("s", S_VALUES)
def test_log_upper_gamma_against_quadrature(s):
    for z in Z_VALUES:
        ref = _quad_upper_gamma(s, z)
        assert log_upper_gamma(s, z) == pytest.approx(ref, rel=1e-10, abs=1e-10), (s, z)


def test_log_upper_gamma_against_mpmath():
    mpmath = pytest.importorskip("mpmath")
    for s in S_VALUES + [-7.5, -12.0]:
        for z in Z_VALUES:
            ref = float(mpmath.log(mpmath.gammainc(s, z)))
            got = log_upper_gamma(s, z)
            assert abs(got - ref) <= 1e-13 * max(1.0, abs(ref)), (s, z, got, ref)
    # the array path agrees with the scalar path
    z = np.array(Z_VALUES)
    for s in (0.7, -0.3, -2.0):
        np.testing.assert_allclose(log_upper_gamma(s, z), [log_upper_gamma(s, v) for v in z],
                                   rtol=1e-14)
    assert upper_gamma(0.0, 1.0) == pytest.approx(float(mpmath.e1(1.0)), rel=1e-14)


def test_scalar_log_gamma_compiled_same_bits_as_python():
    """The likelihood's compiled log Gamma(s, z) is its plain-Python twin to the bit, raises where it raises,
    and agrees with the array path and mpmath."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from avalanche import fits
    from avalanche.fits import _log_gamma_python, _log_gamma_scalar

    assert fits._COMPILED  # this SciPy exports the C functions: the compiled twin is the one tested

    def outcome(f, s, z):
        try:
            return f(s, z)
        except (ValueError, OverflowError) as exc:
            return type(exc)

    @settings(max_examples=400, deadline=None)
    @given(st.floats(-19.9, 30.0), st.floats(-17.0, 2.5))
    def check(s, lz):
        z = 10.0 ** lz
        a, b = outcome(_log_gamma_python, s, z), outcome(_log_gamma_scalar, s, z)
        assert a == b or (a != a and b != b), (s, z, a, b)
        if isinstance(b, float) and math.isfinite(b):
            assert b == pytest.approx(float(log_upper_gamma(s, np.array([z]))[0]), rel=1e-13, abs=1e-13)

    check()
    mpmath = pytest.importorskip("mpmath")
    for s in (0.999, 0.7, 0.3, 1e-6, -0.3, -2.6):  # Gamma(s, 1) of the series by the continued fraction
        for z in (1e-12, 1e-3, 0.5):
            ref = float(mpmath.log(mpmath.gammainc(s, z)))
            assert abs(_log_gamma_scalar(s, z) - ref) <= 1e-13 * max(1.0, abs(ref)), (s, z)


@pytest.mark.parametrize("tau", [0.7, 0.0, -0.5, 1.0, 1.6, 3.0])
def test_truncated_density_normalised_and_cdf_consistent(tau):
    xc, xmin = 5.0, 1e-3
    pdf = lambda x: math.exp(truncated_powerlaw_logpdf(x, tau, xc, xmin))  # noqa: E731
    total = sum(integrate.quad(pdf, a, b, limit=200)[0]
                for a, b in [(xmin, 1e-2), (1e-2, 1.0), (1.0, 10.0), (10.0, np.inf)])
    assert total == pytest.approx(1.0, rel=1e-8)
    for x in (2e-3, 0.5, 7.0, 40.0):
        part = integrate.quad(pdf, xmin, x, limit=200, points=[min(x, 1e-2)])[0]
        assert float(truncated_powerlaw_cdf(x, tau, xc, xmin)) == pytest.approx(part, rel=1e-7)
    assert float(truncated_powerlaw_cdf(xmin, tau, xc, xmin)) == 0.0


@pytest.mark.parametrize("tau,xmin", [(0.7, 1e-4), (-0.5, 1e-4), (1.0, 1e-4), (2.0, 1e-4),
                                      (0.7, 0.5), (-0.5, 2.0), (0.7, 3.0), (0.7, 20.0), (-0.5, 20.0)])
def test_truncated_sampler_matches_cdf(tau, xmin):
    """Both ways of sampling tau < 1 (gamma variates drawn again below xmin, kept where at least half of the gamma
    lies above xmin; the inverse CDF beyond) and the rejection sampler of tau >= 1."""
    x = sample_truncated_powerlaw(4000, tau, 5.0, xmin, rng=11)
    assert x.min() >= xmin
    p = stats.kstest(x, lambda v: truncated_powerlaw_cdf(v, tau, 5.0, xmin)).pvalue
    assert p > 1e-3


def test_other_samplers_and_rng():
    x = sample_powerlaw(4000, 2.5, 2.0, rng=12)
    assert stats.kstest(x, lambda v: powerlaw_cdf(v, 2.5, 2.0)).pvalue > 1e-3
    y = sample_exponential(4000, 0.2, 1.0, rng=13)
    assert stats.kstest(y - 1.0, "expon", args=(0, 5.0)).pvalue > 1e-3
    a = sample_truncated_powerlaw(10, 0.7, 5.0, 1e-7, rng=np.random.default_rng(3))
    b = sample_truncated_powerlaw(10, 0.7, 5.0, 1e-7, rng=3)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError):
        sample_powerlaw(5, 0.9, 1.0)


def test_powerlaw_mle_closed_form():
    x = sample_powerlaw(5000, 2.5, 1.0, rng=14)
    a, s, n = fit_powerlaw(x, 1.0)
    assert a == pytest.approx(1.0 + n / np.sum(np.log(x)))
    assert abs(a - 2.5) < 3 * s and s == pytest.approx((a - 1) / np.sqrt(n))
    lam, sl = fit_exponential(sample_exponential(5000, 0.2, 1.0, rng=15), 1.0)
    assert abs(lam - 0.2) < 3 * sl


def _mixture(rng):
    body = rng.uniform(0.1, 1.0, 300)
    return np.concatenate([body, sample_powerlaw(700, 2.5, 1.0, rng)])


def test_xmin_scan_finds_the_tail():
    x = _mixture(np.random.default_rng(3))
    a, s, xm, nt, d = fit_powerlaw_xmin(x)
    assert 0.9 < xm < 1.3 and abs(a - 2.5) < 3 * s
    assert d == pytest.approx(ks_distance(x[x >= xm], powerlaw_cdf(x[x >= xm], a, xm)))


def test_xmin_and_alpha_agree_with_powerlaw_package():
    powerlaw = pytest.importorskip("powerlaw")
    for seed in (3, 4):
        x = _mixture(np.random.default_rng(seed))
        a, s, xm, nt, _ = fit_powerlaw_xmin(x, min_tail=2)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = powerlaw.Fit(x, verbose=0)
        # the packages differ in how D is evaluated at the data points (the exact sup here,
        # one side of each step there), so allow the xmin to move by a few ranks
        assert xm == pytest.approx(ref.xmin, rel=0.05)
        assert a == pytest.approx(ref.power_law.alpha, abs=2 * s)
        a_fixed, _, _ = fit_powerlaw(x, ref.xmin)
        assert a_fixed == pytest.approx(ref.power_law.alpha, rel=1e-10)


def test_truncated_fit_recovers_paper_law_within_interval():
    # one seeded sample; 200 repetitions gave mean (tau, x_c) = (0.699, 4.99) with spreads
    # (0.008, 0.25), so the estimator is unbiased and about 1 in 20 seeds falls outside a 95 %
    # interval (seed 20 does: 0.715 / 5.55); coverage itself is tested below
    x = sample_truncated_powerlaw(2000, 0.7, 5.0, 1e-7, rng=0)
    f = Fit(x)
    r = f.truncated_power_law
    b = f.bootstrap("truncated_power_law", n_boot=150, rng=21)
    lo, hi = b.interval["tau"]
    assert lo < 0.7 < hi and hi - lo < 0.1
    lo, hi = b.interval["x_c"]
    assert lo < 5.0 < hi and hi - lo < 3.0
    assert abs(r.params["tau"] - 0.7) < 3 * b.se["tau"]
    # against a direct optimisation of the same likelihood
    tau, xc, ll = fit_truncated_powerlaw(x)
    assert ll == pytest.approx(r.loglik, rel=1e-9)
    assert ll >= np.sum(truncated_powerlaw_logpdf(x, 0.7, 5.0, x.min()))


@pytest.mark.parametrize("tau", [-0.5, 0.0, 1.5])
def test_truncated_fit_any_tau(tau):
    x = sample_truncated_powerlaw(3000, tau, 3.0, 1e-2, rng=22)
    t, xc, _ = fit_truncated_powerlaw(x, 1e-2)
    assert abs(t - tau) < 0.12 and abs(xc / 3.0 - 1) < 0.25


def test_goodness_of_fit_and_model_comparison():
    x = sample_truncated_powerlaw(1500, 0.7, 5.0, 1e-5, rng=23)
    f = Fit(x)
    assert f.goodness_of_fit("truncated_power_law", n_boot=40, rng=1).p > 0.05
    assert f.goodness_of_fit("power_law", n_boot=20, rng=1).p == 0.0
    c = f.compare("truncated_power_law", "power_law")
    assert c.nested and c.R > 0 and c.p_nested < 1e-10
    c2 = f.compare("power_law", "truncated_power_law")
    assert c2.R == pytest.approx(-c.R) and c2.p_nested == pytest.approx(c.p_nested)
    e = f.compare("truncated_power_law", "exponential")
    assert e.nested and e.p_nested < 1e-10
    # on pure power-law data the cutoff is not needed
    y = sample_powerlaw(1500, 2.2, 1.0, rng=24)
    g = Fit(y).compare("truncated_power_law", "power_law")
    assert g.p_nested > 0.01
    # the ks mode: semi-parametric bootstrap of the scan
    fk = Fit(_mixture(np.random.default_rng(6)), xmin="ks")
    assert fk.goodness_of_fit("power_law", n_boot=20, rng=2).p > 0.05


def test_lr_helpers():
    r, p = nested_lr_test(10.0, 8.0)
    assert r == 2.0 and p == pytest.approx(stats.chi2.sf(4.0, 1))
    assert nested_lr_test(10.0, 8.0, boundary=True)[1] == pytest.approx(p / 2)
    assert nested_lr_test(8.0, 8.0, boundary=True)[1] == 1.0
    rng = np.random.default_rng(0)
    d = rng.normal(0.1, 1.0, 400)
    R, z, pv = vuong_test(d, np.zeros(400))
    assert R == pytest.approx(d.sum()) and z == pytest.approx(d.sum() / (d.std() * 20))
    assert pv == pytest.approx(2 * stats.norm.sf(abs(z)))


def test_fit_input_checks():
    with pytest.raises(ValueError):
        Fit([1.0, -1.0])
    with pytest.raises(ValueError):
        Fit(np.arange(1.0, 10.0), xmin="mle")
    with pytest.raises(ValueError):
        Fit(np.arange(1.0, 10.0)).fit("lognormal")


def _coverage(reps, n_boot, level, seed):
    rng = np.random.default_rng(seed)
    hits = np.zeros(2, int)
    for _ in range(reps):
        x = sample_truncated_powerlaw(2000, 0.7, 5.0, 1e-7, rng)
        b = Fit(x).bootstrap("truncated_power_law", n_boot=n_boot, level=level, rng=rng)
        hits += [b.interval["tau"][0] <= 0.7 <= b.interval["tau"][1],
                 b.interval["x_c"][0] <= 5.0 <= b.interval["x_c"][1]]
    return hits


def test_bootstrap_coverage_quick():
    # 8 repetitions of a 90 % interval: P(fewer than 5 hits) < 0.5 % for a calibrated interval
    hits = _coverage(8, 40, 0.9, seed=30)
    assert np.all(hits >= 5)


@pytest.mark.validate
def test_bootstrap_coverage():
    reps, level = 100, 0.9  # about 2.5 minutes
    hits = _coverage(reps, 150, level, seed=31)
    lo, hi = stats.binom.ppf([0.0025, 0.9975], reps, level)
    assert np.all((hits >= lo) & (hits <= hi)), hits


def test_scalar_log_gamma_without_scipys_c_functions(monkeypatch):
    """A SciPy whose cython_special lacks gammaincc or gammaln leaves the likelihood in plain Python: the same
    bits, so the same fits."""
    from avalanche import fits

    x = sample_truncated_powerlaw(300, 0.7, 5.0, 0.05, rng=np.random.default_rng(2))
    compiled = fit_truncated_powerlaw(x)
    monkeypatch.setattr(fits, "_COMPILED", False)
    assert fits._log_gamma_scalar(0.3, 1e-3) == fits._log_gamma_python(0.3, 1e-3)
    assert fit_truncated_powerlaw(x) == compiled
    code = ("import numba.extending as e\n"
            "def missing(module, name):\n    raise KeyError(name)\n"
            "e.get_cython_function_address = missing\n"
            "from avalanche import fits\n"
            "print(fits._COMPILED, repr(fits._log_gamma_scalar(0.3, 1e-3)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == "False" and float(out[1]) == fits._log_gamma_python(0.3, 1e-3)
