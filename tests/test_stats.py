"""Table I rows with bootstrap errors, the log-binned density, the Fig. 9 plot."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from avalanche.events import bubble_energy, detect_events
from avalanche.fits import sample_truncated_powerlaw
from avalanche.stats import TableRow, event_rate, log_binned_pdf, plot_pdf, table_row

N = 6


def synthetic_run(n_events, rng, *, e0=50.0, clustered=False, rate=1e-5):
    """Sawtooth energy with sizes from the paper's law (tau = 0.7, x_c = 5 in E_b units).

    With ``clustered``, events come in bursts of ~10 whose sizes share one scale factor, a
    caricature of correlated avalanches (the plain bootstrap underestimates such errors).
    """
    x = sample_truncated_powerlaw(n_events, 0.7, 5.0, 1e-7, rng)
    if clustered:
        scale = np.repeat(rng.lognormal(0.0, 0.8, n_events // 10 + 1), 10)[:n_events]
        x = x * scale
    e_b0 = e0 / N**2
    de = x * e_b0
    gaps = rng.exponential(0.05, n_events)  # strain between events
    if clustered:
        gaps = np.where(np.arange(n_events) % 10 == 0, rng.exponential(0.5, n_events),
                        rng.exponential(0.002, n_events))
    e, g = [e0], [0.0]
    for d, gap in zip(de, gaps):
        e += [e[-1] + 0.5 * d, e[-1] + d]   # load
        g += [g[-1] + 0.5 * gap, g[-1] + gap]
        e.append(e[-1] - d)                  # drop, over a tiny strain
        g.append(g[-1] + 1e-6)
    e.append(e[-1] + 1.0)
    g.append(g[-1] + 0.05)
    g = np.asarray(g)
    e = np.asarray(e)
    series = pd.DataFrame({"step": np.arange(g.size, dtype=np.int64), "time": g / rate,
                           "strain": g, "energy": e, "stress": 0.001 * e})
    return series, de


def test_table_row_values():
    rng = np.random.default_rng(0)
    series, de = synthetic_run(1000, rng)
    ev = detect_events(series, n=N)
    assert len(ev) == de.size
    row = table_row(series, ev, n=N, n_boot=200, rng=1)
    e_b = bubble_energy(series["time"].to_numpy(), series["energy"].to_numpy(), N)
    x = de / e_b
    gamma_m = series["strain"].iloc[-1] - series["strain"].iloc[0]
    assert isinstance(row, TableRow)
    assert row.n == N and row.n_events == de.size
    assert row.strain == pytest.approx(gamma_m)
    assert row.rate == pytest.approx(de.size / ((N * N - 2 * N) * gamma_m))
    assert row.mean == pytest.approx(np.mean(x), rel=1e-9)
    assert row.std == pytest.approx(np.std(x, ddof=1), rel=1e-9)
    assert row.median == pytest.approx(np.median(x), rel=1e-9)
    assert row.e_b == pytest.approx(e_b)
    for k in ("rate_err", "mean_err", "std_err", "median_err", "e_b_err"):
        v = getattr(row, k)
        assert np.isfinite(v) and v > 0
    # errors of the right order: the mean of n iid values has error std/sqrt(n)
    assert 0.5 < row.mean_err / (row.std / np.sqrt(row.n_events)) < 2.0
    d = row.to_dict()
    assert set(d) == {"n", "strain", "n_events", "rate", "mean", "std", "median", "e_b",
                      "rate_err", "mean_err", "std_err", "median_err", "e_b_err"}


def test_rng_forms_and_reproducibility():
    series, _ = synthetic_run(300, np.random.default_rng(1))
    ev = detect_events(series, n=N)
    a = table_row(series, ev, n=N, n_boot=50, rng=7)
    b = table_row(series, ev, n=N, n_boot=50, rng=np.random.default_rng(7))
    assert a == b
    c = table_row(series, ev, n=N, n_boot=50, rng=None)
    assert c.mean == a.mean


def test_plain_bootstrap_and_clustered_events():
    rng = np.random.default_rng(2)
    series, _ = synthetic_run(2000, rng, clustered=True)
    ev = detect_events(series, n=N)
    blk = table_row(series, ev, n=N, n_boot=300, rng=3, n_blocks=40)
    pln = table_row(series, ev, n=N, n_boot=300, rng=3, method="events")
    assert pln.method == "events" and np.isnan(pln.e_b_err)
    assert pln.rate_err == pytest.approx(np.sqrt(pln.n_events) / ((N * N - 2 * N) * pln.strain))
    # correlated bursts: the block bootstrap sees the larger rate and size fluctuations
    assert blk.rate_err > 2.0 * pln.rate_err
    assert blk.mean_err > 1.1 * pln.mean_err  # 1.18 to 1.41 over seeds 2 to 7
    assert pln.to_dict()["e_b_err"] is None


def test_table_row_errors():
    series, _ = synthetic_run(50, np.random.default_rng(3))
    ev = detect_events(series, n=N)
    with pytest.raises(ValueError):
        table_row(series, ev, n=N, method="jackknife")
    flat = series.assign(strain=0.0)
    with pytest.raises(ValueError):
        table_row(flat, ev, n=N)
    with pytest.raises(ValueError):
        event_rate(10, 2, 1.0)


def test_log_binned_pdf():
    rng = np.random.default_rng(4)
    x = rng.exponential(1.0, 20000)
    tab = log_binned_pdf(x, bins_per_decade=4)
    assert list(tab.columns) == ["left", "right", "center", "count", "density", "density_err"]
    assert tab["count"].sum() == x.size
    assert np.sum(tab["density"] * (tab["right"] - tab["left"])) == pytest.approx(1.0)
    np.testing.assert_allclose(tab["center"], np.sqrt(tab["left"] * tab["right"]))
    np.testing.assert_allclose(np.diff(np.log10(tab["left"])), 0.25)
    # compare with the exact bin averages of exp(-x), within 4 Poisson sigma
    exact = (np.exp(-tab["left"]) - np.exp(-tab["right"])) / (tab["right"] - tab["left"])
    ok = tab["count"] > 20
    z = (tab["density"][ok] - exact[ok]) / tab["density_err"][ok]
    assert np.all(np.abs(z) < 4)
    # a restricted range keeps the normalisation to all events
    part = log_binned_pdf(x, x_min=0.1, x_max=1.0)
    frac = np.mean((x >= 0.1) & (x <= 1.0))
    assert np.sum(part["density"] * (part["right"] - part["left"])) == pytest.approx(frac, rel=1e-3)
    assert len(log_binned_pdf([])) == 0
    assert len(log_binned_pdf([2.0, 2.0])) == 1


def test_plot_pdf():
    rng = np.random.default_rng(5)
    tables = {n: log_binned_pdf(sample_truncated_powerlaw(500, 0.7, 5.0, 1e-7, rng))
              for n in (6, 12)}
    ax = plot_pdf(tables, curves={"model": (np.array([1e-6, 10.0]), np.array([1e3, 1e-3]))})
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert len(ax.get_legend().get_texts()) == 3


def test_no_pyplot_at_import():
    code = ("import sys, avalanche.stats, avalanche.fits, avalanche.events, avalanche.runio;"
            "print('matplotlib.pyplot' in sys.modules, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.validate
def test_block_bootstrap_error_is_calibrated():
    """Over independent runs, (estimate - truth) / bootstrap error ~ N(0, 1)."""
    reps = 60
    means, errs = [], []
    for r in range(reps):
        series, _ = synthetic_run(600, np.random.default_rng(100 + r), clustered=True)
        ev = detect_events(series, n=N)
        row = table_row(series, ev, n=N, n_boot=300, rng=r)
        means.append(row.mean)
        errs.append(row.mean_err)
    spread = np.std(means, ddof=1)
    assert 0.7 < np.median(errs) / spread < 1.4
