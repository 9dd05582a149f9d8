"""G and tau_r from synthetic step-strain records with a known slowest rate."""
import numpy as np
import pytest

from analysis.stepstrain import StepStrain, relaxation_time, shear_modulus


def synthetic(t, taus, amps, E_inf=57.3, scale=1e-6):
    # scale: excess over E_inf; float64 resolves it to eps * E_inf / scale ~ 1e-8,
    # so round-off stays far below the fit window's last decade (1e-4)
    return E_inf + scale * sum(a * np.exp(-t / tau) for a, tau in zip(amps, taus))


@pytest.mark.parametrize("taus,amps", [((1.0, 10.0, 100.0), (0.5, 0.3, 0.2)),
                                       ((0.3, 5.0, 400.0), (0.7, 0.25, 0.05)),
                                       ((0.05, 2.0, 30.0, 3000.0), (0.4, 0.3, 0.2, 0.1))])
def test_slowest_rate_recovered(taus, amps):
    t = np.logspace(-2, np.log10(30 * taus[-1]), 800)
    E = synthetic(t, taus, amps)
    tau, err, E_inf = relaxation_time(t, E)
    # faster modes bias the fit slightly; the error bar (fit + window shift) covers it
    assert abs(tau - taus[-1]) < 2 * err + 1e-6 * taus[-1]
    assert err < 5e-3 * taus[-1]
    assert E_inf == pytest.approx(57.3, abs=1e-12)


def test_noisy_record_error_bar_covers_truth():
    rng = np.random.default_rng(2)
    t = np.linspace(0, 2000, 4000)
    E = synthetic(t, (3.0, 200.0), (0.6, 0.4)) + 1e-6 * 2e-5 * rng.standard_normal(t.size)
    tau, err, _ = relaxation_time(t, E, start=1e-2, stop=1e-3)
    assert abs(tau - 200.0) < 3 * err + 1.0
    assert err < 20


def test_shear_modulus_and_class():
    t = np.logspace(-2, 4, 500)
    gamma = 1e-5
    G = 0.37
    sigma = gamma * (G + 0.5 * np.exp(-t / 20.0) - 0.2 * np.exp(-t / 300.0))
    E = synthetic(t, (20.0, 300.0), (1.0, 0.5))
    g, spread = shear_modulus(t, sigma, gamma)
    assert g == pytest.approx(G, rel=1e-6) and spread < 1e-6
    ss = StepStrain().compute(t, E, sigma, gamma, P=np.full(t.size, 0.8), Z=4.2)
    assert ss.G == pytest.approx(G, rel=1e-6)
    assert ss.tau_r == pytest.approx(300.0, rel=1e-3)
    assert ss.result.P == 0.8 and ss.result.Z == 4.2
    with pytest.raises(ValueError):
        shear_modulus(t, sigma, 0.0)
    with pytest.raises(ValueError):
        relaxation_time(t[::-1], E)
