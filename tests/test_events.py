"""Event detection: hand-built series, the noise floor, ties, censoring, subsampling."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avalanche.events import (
    EVENT_COLUMNS, bubble_energy, detect_events, estimate_n_terms, find_drops, noise_floor,
    threshold_sensitivity,
)


def frame(energy, *, time=None, stress=None):
    e = np.asarray(energy, dtype=np.float64)
    t = np.arange(e.size, dtype=np.float64) if time is None else np.asarray(time, float)
    return pd.DataFrame({
        "step": np.arange(e.size, dtype=np.int64) * 10, "time": t, "strain": 1e-5 * t,
        "energy": e, "stress": e * 0.01 if stress is None else np.asarray(stress, float),
    })


def sawtooth(n_events, rng, *, e0=50.0, noise=0.0, pts_load=6, pts_drop=4):
    """A loading/unloading series with known drops: linear rises and monotone drops.

    Returns the series (every sample, strictly monotone pieces so the only extrema are the
    turning points) and the true drop sizes.
    """
    sizes = np.exp(rng.uniform(np.log(1e-6), np.log(20.0), n_events))
    e = [e0]
    t = [0.0]
    for s in sizes:
        # load by the size of the coming drop (so E is stationary), over a random strain
        dur = rng.exponential(500.0) + 10.0
        frac = np.sort(rng.uniform(0, 1, pts_load - 1))
        base, t0 = e[-1], t[-1]
        for f in np.append(frac, 1.0):
            e.append(base + s * f)
            t.append(t0 + dur * f)
        # the drop: concave, monotone, over a few tau_d
        top, t1 = e[-1], t[-1]
        g = np.sort(rng.uniform(0, 1, pts_drop - 1))
        for f in np.append(g, 1.0):
            e.append(top - s * np.sqrt(f))
            t.append(t1 + 5.0 * f)
    # a final rise so that the last drop is confirmed
    e.append(e[-1] + 1.0)
    t.append(t[-1] + 100.0)
    e = np.asarray(e)
    if noise:
        e = e + noise * rng.standard_normal(e.size) * np.spacing(e)
    return frame(e, time=np.asarray(t)), sizes


# --- hand-built ---------------------------------------------------------------------------

def test_hand_built_events():
    e = [0.0, 1.0, 3.0, 2.0, 0.5, 1.0, 4.0, 3.9, 3.0, 5.0]
    ev = detect_events(frame(e), e_b=1.0, threshold=0.0)
    assert list(ev.columns) == list(EVENT_COLUMNS)
    assert ev["start"].tolist() == [2, 6]
    assert ev["end"].tolist() == [4, 8]
    np.testing.assert_allclose(ev["dE"], [2.5, 1.0])
    np.testing.assert_allclose(ev["x"], [2.5, 1.0])
    assert ev["step_start"].tolist() == [20, 60]
    np.testing.assert_allclose(ev["duration"], [2.0, 2.0])
    np.testing.assert_allclose(ev["d_sigma"], [0.025, 0.01])
    assert not ev["censored"].any()


def test_ties_do_not_split_or_end_an_event():
    # plateau on top, inside the drop, and at the bottom
    e = [0.0, 2.0, 2.0, 2.0, 1.5, 1.5, 1.0, 1.0, 1.0, 3.0]
    s, en, lc, rc = find_drops(np.array(e), 0.0)
    assert s.tolist() == [3]  # last sample of the top plateau: where the drop begins
    assert en.tolist() == [6]  # first sample at the bottom
    assert not lc.any() and not rc.any()


def test_flat_series_has_no_events():
    assert len(detect_events(frame(np.full(100, 7.0)), e_b=1.0, threshold=0.0)) == 0


def test_censored_drops():
    e = [5.0, 4.0, 3.0, 4.0, 6.0, 2.0]  # starts inside a drop, ends inside one
    s, en, lc, rc = find_drops(np.array(e))
    assert s.tolist() == [0, 4] and en.tolist() == [2, 5]
    assert lc.tolist() == [True, False] and rc.tolist() == [False, True]
    assert len(detect_events(frame(e), e_b=1.0, threshold=0.0)) == 0
    ev = detect_events(frame(e), e_b=1.0, threshold=0.0, keep_censored=True)
    assert ev["censored"].tolist() == [True, True]


# --- noise floor ---------------------------------------------------------------------------

def test_noise_floor_formula():
    e = np.array([1.0, -4.0, 2.0])
    assert noise_floor(e, n_terms=100, factor=3.0) == pytest.approx(
        3.0 * np.finfo(float).eps * 4.0 * 10.0)
    assert estimate_n_terms(6) == 108 and estimate_n_terms(4, dim=3) == 384
    with pytest.raises(ValueError):
        noise_floor(e, n_terms=1, factor=-1.0)


def test_roundoff_noise_alone_gives_no_events():
    rng = np.random.default_rng(0)
    e = 37.25 + 37.25 * 1e-16 * rng.standard_normal(20000)
    assert len(find_drops(e, 0.0)[0]) > 1000  # the literal definition counts noise
    assert len(detect_events(frame(e), n=6)) == 0
    assert len(detect_events(frame(e), e_b=1.0, n_terms=1)) == 0


def test_rising_series_with_ulp_noise_gives_no_events():
    rng = np.random.default_rng(1)
    base = np.linspace(10.0, 10.0 + 1e-11, 50000)  # rises by ~0.1 ulp per sample
    e = base + rng.integers(-4, 5, base.size) * np.spacing(base)
    assert len(find_drops(e, 0.0)[0]) > 1000
    assert len(detect_events(frame(e), n=6)) == 0


def test_noise_rise_inside_a_drop_does_not_split_it():
    drop = np.linspace(10.0, 5.0, 101)
    drop[50] = drop[49] + 1e-14  # an ulp-level kick upwards, half way down
    e = np.concatenate([[4.0], drop, [8.0]])
    assert len(detect_events(frame(e), e_b=1.0, threshold=0.0)) == 2
    ev = detect_events(frame(e), n=6)
    assert len(ev) == 1
    assert ev["dE"].iloc[0] == pytest.approx(5.0)


def test_subthreshold_dip_in_a_rise_is_merged_into_the_rise():
    e = np.array([1.0, 2.0, 2.0 - 1e-15, 3.0, 1.0, 4.0])
    ev = detect_events(frame(e), n=6)
    assert ev["start"].tolist() == [3] and ev["end"].tolist() == [4]


@given(st.lists(st.integers(0, 6), min_size=1, max_size=40), st.integers(0, 3))
@settings(max_examples=300, deadline=None)
def test_reduced_scan_equals_plain_scan(values, thr):
    x = np.asarray(values, dtype=np.float64)
    a = find_drops(x, float(thr))
    b = find_drops(x, float(thr), reduce=False)
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)


@given(st.lists(st.integers(0, 6), min_size=2, max_size=40), st.integers(0, 2))
@settings(max_examples=200, deadline=None)
def test_drops_exceed_threshold_and_alternate(values, thr):
    x = np.asarray(values, dtype=np.float64)
    s, e, lc, rc = find_drops(x, float(thr))
    assert np.all(x[s] - x[e] > thr)
    assert np.all(s < e)
    assert np.all(e[:-1] < s[1:])


# --- non-uniform sampling -----------------------------------------------------------------

def _extrema_and_stride(e, k):
    d = np.diff(e)
    ext = np.flatnonzero(np.sign(d[1:]) != np.sign(d[:-1])) + 1
    keep = np.union1d(np.union1d(ext, np.arange(0, e.size, k)), [0, e.size - 1])
    return keep


@pytest.mark.parametrize("seed,k", [(2, 3), (3, 7), (4, 50)])
def test_subsample_keeping_extrema_gives_same_events(seed, k):
    rng = np.random.default_rng(seed)
    full, sizes = sawtooth(150, rng, noise=3.0)
    ev_full = detect_events(full, n=6)
    keep = _extrema_and_stride(full["energy"].to_numpy(), k)
    sub = full.iloc[keep].reset_index(drop=True)
    e_b = bubble_energy(full["time"].to_numpy(), full["energy"].to_numpy(), 6)
    ev_full = detect_events(full, n=6, e_b=e_b)
    ev_sub = detect_events(sub, n=6, e_b=e_b, threshold=ev_full.attrs["threshold"])
    for col in ("step_start", "step_end", "dE", "time_start", "time_end", "d_sigma"):
        np.testing.assert_array_equal(ev_full[col].to_numpy(), ev_sub[col].to_numpy())
    assert len(sub) < len(full)


def test_sawtooth_events_are_recovered():
    rng = np.random.default_rng(5)
    series, sizes = sawtooth(300, rng, noise=2.0)
    ev = detect_events(series, n=6)
    assert len(ev) == sizes.size
    np.testing.assert_allclose(ev["dE"], sizes, rtol=1e-7, atol=1e-11)


def test_bubble_energy_is_time_weighted():
    t = np.array([0.0, 0.1, 0.2, 0.3, 10.0])
    e = 2.0 + 3.0 * t  # linear: the trapezoid rule is exact
    assert bubble_energy(t, e, 2) == pytest.approx((2.0 + 1.5 * 10.0) / 4.0)
    assert bubble_energy(t, e, 2) != pytest.approx(np.mean(e) / 4.0)
    with pytest.raises(ValueError):
        bubble_energy(np.zeros(3), np.ones(3), 2)


def test_threshold_sensitivity_plateau():
    rng = np.random.default_rng(6)
    series, sizes = sawtooth(100, rng, noise=4.0)
    # long noisy flat stretches between events are where round-off would fake events
    flat = 100.0 + 100.0 * 2e-16 * rng.standard_normal(3000)
    e = np.concatenate([series["energy"].to_numpy(), flat])
    t = np.concatenate([series["time"].to_numpy(),
                        series["time"].iloc[-1] + 1.0 + np.arange(flat.size)])
    tab = threshold_sensitivity(frame(e, time=t), n=6, factors=(0.0, 4.0, 16.0, 256.0, 1e4))
    assert list(tab.columns) == ["factor", "threshold", "threshold_x", "n_events",
                                 "median_x", "mean_x", "min_x"]
    counts = tab.set_index("factor")["n_events"]
    assert counts[0.0] > counts[16.0]
    # sizes go down to 1e-6 of ~50: the plateau holds over four decades of the factor
    assert counts[4.0] == counts[16.0] == counts[256.0] == counts[1e4] == sizes.size


def test_detect_on_stress():
    e = [0.0, 1.0, 3.0, 2.0, 0.5, 1.0]
    sig = [0.0, 0.1, 0.3, 0.35, 0.05, 0.2]  # the stress peaks one sample later
    ev = detect_events(frame(e, stress=sig), e_b=1.0, on="stress", threshold=0.0)
    assert ev["start"].tolist() == [3] and ev["end"].tolist() == [4]
    np.testing.assert_allclose(ev["d_sigma"], [0.3])
    np.testing.assert_allclose(ev["dE"], [1.5])


def test_bad_input():
    with pytest.raises(ValueError):
        find_drops(np.array([1.0, np.nan, 2.0]))
    with pytest.raises(ValueError):
        detect_events({"energy": [1.0, 2.0]})
    with pytest.raises(ValueError):
        detect_events(frame([1.0, 2.0]), on="pressure")
