"""Rheology: the constant-stress protocols (simcore.stress), the flow-curve statistics and fits
(avalanche.rheology) and the `avalanche ramp` / `avalanche flow` commands, on small systems."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from avalanche import rheology as rh
from avalanche import cmd_flow, cmd_ramp
from avalanche.cli import build_parser, main
from simcore import protocols, runfile, stress
from simcore.protocols import Recording
from simcore.settings import default_settings
from simcore.system import SystemParams

SMALL = SystemParams(n=6, phi=1.0, w=0.75, seed=3)


# ---------------------------------------------------------------- analytic and synthetic checks
def test_eq7_is_the_mean_rate_of_the_sawtooth_model_of_eq6():
    """Integrate Eq. 6 over many sawtooth cycles (stress G gamma up to sigma_y, then back to 0)."""
    G, sy, mu = 0.5, 0.01, 10.0
    gy = sy / G
    for sa in (0.0102, 0.012, 0.03, 0.3):
        ev = lambda t, g: g[0] - gy  # noqa: E731
        ev.terminal = True
        sol = solve_ivp(lambda t, g: [(sa - G * g[0]) / mu], (0, 1e9), [0.0], events=ev, rtol=1e-10, atol=1e-14)
        period = sol.t_events[0][0]
        assert rh.eq7_rate([sa], sy, mu)[0] == pytest.approx(gy / period, rel=1e-6)
    assert rh.eq7_rate([0.5 * sy, sy], sy, mu).tolist() == [0.0, 0.0]
    assert rh.eq7_rate([1e4 * sy], sy, mu)[0] == pytest.approx(1e4 * sy / mu, rel=1e-3)


def test_bingham_intervals_cover_the_truth_at_their_level():
    rng = np.random.default_rng(0)
    rate = np.logspace(-4, -1, 8)
    err = 0.001 * np.ones_like(rate)
    hits = 0
    for _ in range(300):
        s = 0.01 + 2.0 * rate + rng.normal(0, err)
        f = rh.fit_bingham(rate, s, err)
        hits += f["sigma_y_lo"] <= 0.01 <= f["sigma_y_hi"] and f["mu_p_lo"] <= 2.0 <= f["mu_p_hi"]
    # both at 95 % and nearly independent here: about 90 %; a binomial 300-draw window
    assert 0.84 < hits / 300 < 0.97


def test_herschel_bulkley_recovers_the_exponent_and_wins_on_aic():
    rng = np.random.default_rng(1)
    rate = np.logspace(-5, 0, 12)
    err = 2e-4 * np.ones_like(rate)
    s = 0.01 + 0.05 * rate ** 0.5 + rng.normal(0, err)
    hb, b = rh.fit_herschel_bulkley(rate, s, err), rh.fit_bingham(rate, s, err)
    assert hb["n_lo"] < 0.5 < hb["n_hi"] and hb["n_hi"] - hb["n_lo"] < 0.1
    assert hb["aic"] < b["aic"] - 10
    lin = 0.01 + 0.05 * rate + rng.normal(0, err)
    assert rh.fit_herschel_bulkley(rate, lin, err)["n_lo"] < 1.0 < rh.fit_herschel_bulkley(rate, lin, err)["n_hi"]


def test_block_bootstrap_matches_the_iid_error():
    rng = np.random.default_rng(2)
    x = rng.normal(0, 1, 4000)
    se, = rh.block_bootstrap(x, [np.mean], n_blocks=40, n_boot=800, rng=3)
    assert se == pytest.approx(1 / math.sqrt(len(x)), rel=0.15)


# ---------------------------------------------------------------- the stress ramp
@pytest.fixture(scope="module")
def small_ramp(tmp_path_factory):
    path = tmp_path_factory.mktemp("ramp") / "r.h5"
    stress.stress_ramp(path, SMALL, stress_step=1e-3, signs=(1.0, -1.0))
    return path


def test_ramp_static_points_balance_the_applied_stress(small_ramp):
    attrs = runfile.read_parameters(small_ramp)
    obs = runfile.read_observables(small_ramp, stress.RAMP_SERIES)
    assert attrs["complete"] and set(np.unique(obs["branch"])) == {-1.0, 1.0}
    np.testing.assert_allclose(obs["shear_stress"], obs["applied_stress"], atol=1e-9)
    assert np.all(obs["residual_force"] < 1e-10)
    assert np.all(np.sign(obs["strain"]) == obs["branch"])
    for key in ("positive", "negative"):
        low, high = attrs[f"yield_stress_{key}_low"], attrs[f"yield_stress_{key}_high"]
        assert high == pytest.approx(low + 1e-3) and attrs[f"yield_stress_{key}_stop"] in ("flow", "unresolved")


def test_ramp_releases_return_to_zero_while_reversible(small_ramp):
    pts = stress.ramp_points(small_ramp)[1.0]
    rel = pts["released_strain"]
    assert abs(rel[0]) < 1e-8  # the first, linear level springs back
    s = rh.ramp_summary(pts, runfile.read_parameters(small_ramp), 1.0)
    assert 0 < s["reversible_up_to"] <= s["largest_static_strain"]
    assert s["G_first_level"] == pytest.approx(pts["applied_stress"][0] / pts["strain"][0])
    assert s["G"] == pytest.approx(s["G_first_level"], rel=0.3) and s["G"] > 0


def test_ramp_modulus_equals_the_step_strain_modulus_of_the_same_packing(tmp_path):
    """Linear response: sigma/gamma under a tiny applied stress is the G of a tiny step strain."""
    from analysis.stepstrain import shear_modulus

    r = tmp_path / "r.h5"
    stress.stress_ramp(r, SMALL, stress_step=1e-6, max_points=1, signs=(1.0,), release=False)
    g_ramp = stress.ramp_points(r)[1.0]
    g_ramp = g_ramp["applied_stress"][0] / g_ramp["strain"][0]
    s = tmp_path / "s.h5"
    protocols.step_strain(s, SMALL, gamma=1e-6, t_end=3e3)
    o = runfile.read_observables(s, ("shear_stress",))
    g_step, _ = shear_modulus(o["time"], o["shear_stress"], 1e-6, tail=0.05)
    assert g_ramp == pytest.approx(g_step, rel=2e-3)
    assert runfile.read_parameters(r)["G_linear_positive"] == pytest.approx(g_step, rel=2e-3)


def test_interrupted_ramp_resumes_to_the_same_bits(tmp_path):
    ref = tmp_path / "ref.h5"
    stress.stress_ramp(ref, SMALL, stress_step=2e-3, signs=(1.0, -1.0))
    part = tmp_path / "part.h5"
    seen = []

    def stop(d):
        seen.append(d)
        if len(seen) == 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        stress.stress_ramp(part, SMALL, stress_step=2e-3, signs=(1.0, -1.0), progress=stop)
    assert not runfile.read_parameters(part).get("complete")
    stress.stress_ramp(part, SMALL, stress_step=2e-3, signs=(1.0, -1.0), resume=True)
    a, b = (runfile.read_observables(p, stress.RAMP_SERIES) for p in (ref, part))
    for k in stress.RAMP_SERIES:
        np.testing.assert_array_equal(a[k], b[k])
    pa, pb = runfile.read_parameters(ref), runfile.read_parameters(part)
    assert all(pa[k] == pb[k] for k in pa if k.startswith(("yield_stress", "G_linear")))


# ---------------------------------------------------------------- constant-stress flow
def test_stress_flow_below_yield_stops_at_the_ramps_static_strain(tmp_path):
    r = tmp_path / "r.h5"
    stress.stress_ramp(r, SMALL, stress_step=1e-3, max_points=1, signs=(1.0,), release=False)
    f = tmp_path / "f.h5"
    stress.stress_flow(f, SMALL, stress=1e-3, t_end=1e5)
    out = rh.flow_rate(f)
    assert out["static"] and out["rate"] == 0.0
    assert out["strain_final"] == pytest.approx(stress.ramp_points(r)[1.0]["strain"][0], abs=1e-8)


def test_stress_flow_above_yield_flows_and_refuses_fire(tmp_path):
    f = tmp_path / "f.h5"
    stress.stress_flow(f, SMALL, stress=0.2, t_end=200.0, samples=200)
    out = rh.flow_rate(f)
    assert not out["static"] and out["rate"] > 0 and out["rate_err"] < 0.2 * out["rate"]
    with pytest.raises(ValueError, match="overdamped"):
        stress.stress_flow(f, SMALL, stress.RampSettings(method="fire"), stress=0.2, t_end=1.0, overwrite=True)


# ---------------------------------------------------------------- flow-curve statistics
def test_flow_point_average_matches_every_step(tmp_path):
    """The stride samples' average equals the full-resolution time average within its error."""
    st = default_settings(2, dt=0.1)
    paths = []
    for stride in (1, 10):
        p = tmp_path / f"s{stride}.h5"
        protocols.steady_shear(p, SMALL, st, rate=1e-2, strain=1.5, record=Recording(stride=stride))
        paths.append(p)
    full, thin = (rh.flow_point(p, skip_strain=0.3, n_boot=200, rng=0) for p in paths)
    assert thin["stored"] < full["stored"] / 5
    assert thin["mean"] == pytest.approx(full["mean"], abs=2 * thin["mean_err"])
    assert thin["max"] == full["max"]  # extrema are stored at any stride
    assert thin["max"] >= thin["mean"] + thin["rms"] > thin["mean"]


def test_flow_point_of_an_error_controlled_run_agrees_with_the_fixed_step(tmp_path):
    """Time averages over non-uniform steps (rosenbrock) against the fixed step's, same packing and rate."""
    out = {}
    for name, st in (("fixed", default_settings(2, dt=0.1)),
                     ("ros", default_settings(2, integrator="rosenbrock", dt=0.1, tol=1e-5))):
        p = tmp_path / f"{name}.h5"
        protocols.steady_shear(p, SMALL, st, rate=1e-2, strain=1.5, record=Recording(stride=10))
        out[name] = rh.flow_point(p, skip_strain=0.3, n_boot=200, rng=0)
    a, b = out["fixed"], out["ros"]
    assert b["integrator"] == "rosenbrock" and b["steps"] != a["steps"]
    assert abs(a["mean"] - b["mean"]) < 3 * math.hypot(a["mean_err"], b["mean_err"])


def test_fast_shear_with_deep_overlaps_runs_only_when_allowed(tmp_path):
    from simcore.runner import BlowUpError

    st = default_settings(2, dt=1e-4)
    with pytest.raises(BlowUpError, match="overlap"):
        protocols.steady_shear(tmp_path / "a.h5", SMALL, st, rate=10.0, strain=1.5)
    st = default_settings(2, dt=1e-4, allow_deep_overlaps=True)
    protocols.steady_shear(tmp_path / "b.h5", SMALL, st, rate=10.0, strain=1.5)
    assert runfile.read_parameters(tmp_path / "b.h5")["allow_deep_overlaps"]


# ---------------------------------------------------------------- the commands
def test_ramp_command_end_to_end(tmp_path, capsys):
    args = ["ramp", "--n", "5", "--stress-step", "2e-3", "--scheduler", "serial", "--runs-dir", str(tmp_path / "runs"),
            "--out-dir", str(tmp_path / "out"), "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert {b["direction"] for b in out["branches"]} == {"positive", "negative"}
    for b in out["branches"]:
        assert b["yield_stress_low"] < b["yield_stress_high"] and b["G"] > 0
        assert b["G"] == pytest.approx(b["G_step_strain"], rel=2e-3)  # the linear probe
    assert (tmp_path / "out" / "fig6.png").stat().st_size > 1000
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(cmd_ramp.outputs(build_parser().parse_args(args)))
    assert main(args) == 2 and "pass --overwrite" in capsys.readouterr().err  # its tables are there
    assert main(args + ["--overwrite"]) == 0  # a rerun skips every run
    assert capsys.readouterr().err.count(": skipped") == 3


def test_flow_command_end_to_end(tmp_path, capsys):
    args = ["flow", "--n", "5", "--rates", "1e-2", "3e-2", "1e-1", "3e-1", "--strain", "1.2", "--skip-strain", "0.3",
            "--fit-max-rate", "1", "--stresses", "0.1", "--stress-time", "300", "--aspect", "1", "2",
            "--scheduler", "serial",
            "--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out"), "--json", "--bootstrap", "100"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert [p["rate"] for p in out["points"]] == [1e-2, 3e-2, 1e-1, 3e-1]
    assert "sigma_y" in out["fits"]["bingham_max"]
    sc = out["stress_controlled"]
    assert [r["aspect"] for r in sc] == [1, 2] and all(r["rate"] > 0 and r["rate_cv"] >= 0 for r in sc)
    assert (tmp_path / "out" / "fig7.png").stat().st_size > 1000
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(cmd_flow.outputs(build_parser().parse_args(args)))


def test_rheology_commands_refuse_bad_input_before_any_work(tmp_path, tmp_path_factory, capsys):
    blocker = tmp_path_factory.mktemp("blocker") / "file"
    blocker.write_text("")
    out = tmp_path_factory.mktemp("out")  # empty: no earlier outputs to refuse
    for argv, named in ((["flow", "--rates", "-1"], "--rates"),
                        (["flow", "--strain", "0.2", "--skip-strain", "0.5"], "--strain must exceed --skip-strain"),
                        (["ramp", "--stress-step", "0"], "--stress-step"),
                        (["flow", "--fit-max-rate", "0"], "leaves 0 of the 13 rates"),  # nothing left to fit
                        (["ramp", "--out-dir", str(blocker / "out")], "not a writable directory")):
        assert main(argv + ["--runs-dir", str(tmp_path)] + ([] if "--out-dir" in argv else ["--out-dir", str(out)])) == 2
        assert named in capsys.readouterr().err, argv
    assert not any(tmp_path.iterdir()) and not any(out.iterdir())


# ---------------------------------------------------------------- against the paper (pytest -m validate)
@pytest.mark.validate
def test_ramp_yield_stress_and_reversibility_match_the_paper(tmp_path, capsys):
    """12 x 12, phi = 1, w = 0.75, four packings x two directions (about 4 minutes on 2 cores).

    The paper's single packing: yield stress slightly below 0.013, reversible up to a strain
    of 0.03.  Each must lie within two standard deviations of our eight branches; the
    linear probe equals the step-strain G of the same packing."""
    assert main(["ramp", "--seeds", "4", "--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path),
                 "--json", "--no-figures"]) == 0
    out = json.loads(capsys.readouterr().out)
    sp = out["spread"]
    for key, paper in (("yield_stress_high", 0.013), ("reversible_up_to", 0.03)):
        assert abs(sp[key]["mean"] - paper) < 2 * sp[key]["sd"], (key, sp[key])
    for b in out["branches"]:
        assert b["G"] == pytest.approx(b["G_step_strain"], rel=1e-3)
        assert b["yield_stress_high"] - b["yield_stress_low"] == pytest.approx(2e-4)


@pytest.mark.validate
def test_flow_curve_matches_the_papers_bingham_fit(tmp_path, capsys):
    """Fig. 7's Bingham fit of the maximum: sigma_y = 0.01, mu_p = 10 tau_d (given to one and two
    figures).  Our driving stress (springs plus the walls' drag) must give both to that precision;
    the springs alone give a plastic viscosity two orders smaller (about 2 minutes)."""
    assert main(["flow", "--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path), "--json",
                 "--no-figures"]) == 0
    fits = json.loads(capsys.readouterr().out)["fits"]
    b = fits["bingham_drive_max"]
    assert abs(b["sigma_y"] - 0.01) < 0.005 and abs(b["mu_p"] - 10.0) < 1.0
    assert fits["bingham_max"]["mu_p"] < 0.05 * b["mu_p"]
