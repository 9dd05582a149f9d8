"""``rkc`` with local substeps (``IntegratorSettings(local_steps=True)``, :mod:`simcore.steppers.localsteps`):
its refusals, that it refines, that it keeps the global step's events and positions, and that its record
and state do not depend on how a run is chunked or resumed."""
import numpy as np
import pytest

from avalanche.events import detect_events
from simcore.minimize import equilibrate
from simcore.protocols import wall_energy
from simcore.runner import Runner
from simcore.settings import IntegratorSettings
from simcore.steppers import localsteps
from simcore.system import SystemParams, build_system

RATE = 1e-4


@pytest.fixture(scope="module")
def foam():
    s = build_system(SystemParams(n=12, phi=1.0, w=0.75, seed=3))
    equilibrate(s)
    return s


def _run(foam, strain, chunk=None, **kw):
    r = Runner(foam, IntegratorSettings(integrator="rkc", tol=1e-5, **kw), rate=RATE, e_wall=wall_energy(foam),
               stride=0)
    t_end = strain / RATE
    if chunk is None:
        return r, r.advance(until=t_end)
    parts = []
    while r.time < t_end:
        nxt = min(t_end, r.time + chunk)
        parts.append(r.advance(until=nxt, final=(nxt == t_end)))
    return r, {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _events(out, n=12):
    return detect_events({k: out[k] for k in ("time", "energy", "strain", "stress", "step")}, n=n)["x"].to_numpy()


def test_local_steps_are_refused_outside_rkc_and_unless_a_bool():
    with pytest.raises(ValueError, match="rkc"):
        IntegratorSettings(integrator="rosenbrock", local_steps=True)
    with pytest.raises(ValueError, match="True or False"):
        IntegratorSettings(integrator="rkc", local_steps=1)


def test_a_buffer_too_small_for_the_samples_within_a_step_and_frames_between_are_refused(foam):
    with pytest.raises(ValueError, match="buffer"):
        Runner(foam, IntegratorSettings(integrator="rkc", local_steps=True), rate=RATE, buffer=64)
    with pytest.raises(ValueError, match="frame_every"):
        Runner(foam, IntegratorSettings(integrator="rkc", local_steps=True), rate=RATE, frame_every=10)
    assert IntegratorSettings(integrator="rkc", local_steps=np.True_).local_steps is True


def test_local_steps_refine_and_keep_the_global_steps_events(foam):
    """Against the global step at the same tolerance and the same longest step: the same number of events with
    sizes within a few per cent, while the trajectories differ (the refinement ran) and the local run takes
    fewer force passes."""
    strain = 1.5
    glob, out_g = _run(foam, strain, dt_max=localsteps.H_MAX)
    loc, out_l = _run(foam, strain, local_steps=True)
    assert type(loc.scheme).__name__ == "LocalRKC"
    xg, xl = _events(out_g), _events(out_l)
    assert xg.size >= 10
    assert abs(xl.size - xg.size) <= 1
    assert abs(np.median(xl) / np.median(xg) - 1.0) < 0.05
    assert not np.array_equal(glob.pos, loc.pos)
    assert np.abs(glob.pos - loc.pos).max() < 0.05  # the same quasi-static path
    assert loc.state["cg_iterations"][0] < glob.state["cg_iterations"][0]


def test_positions_before_the_first_event_follow_a_tight_global_step(foam):
    """Where nothing rearranges yet, the local run stays as close to a tight global run as the global run at the
    same tolerance does."""
    t_end = 60.0
    def pos(**kw):
        r = Runner(foam, IntegratorSettings(integrator="rkc", **kw), rate=RATE, stride=0)
        r.advance(until=t_end)
        return r.pos
    ref = pos(tol=1e-9)
    err_global = np.abs(pos(tol=1e-5) - ref).max()
    err_local = np.abs(pos(tol=1e-5, local_steps=True) - ref).max()
    assert err_local < 10 * max(err_global, 1e-6)


def test_record_and_state_do_not_depend_on_the_chunking(foam):
    """Chunks of 37 steps (a step's samples within it count as steps) give the bits of one chunk."""
    st = IntegratorSettings(integrator="rkc", tol=1e-5, local_steps=True)
    one = Runner(foam, st, rate=RATE, stride=0)
    out1 = one.advance(until=200.0)
    many = Runner(foam, st, rate=RATE, stride=0, buffer=300)
    parts = []
    while many.step < one.step:
        left = one.step - many.step
        parts.append(many.advance(steps=min(37, left), until=200.0, final=left <= 37))
    assert np.array_equal(one.pos, many.pos) and one.time == many.time and one.step == many.step
    for k in ("time", "energy", "stress", "step"):
        assert np.array_equal(out1[k], np.concatenate([p[k] for p in parts])), k


def test_a_resumed_runner_goes_on_with_the_same_bits(foam):
    from simcore.state import checkpoint_fields

    st = IntegratorSettings(integrator="rkc", tol=1e-5, local_steps=True)
    r = Runner(foam, st, rate=RATE, stride=0)
    r.advance(until=80.0)
    cp = checkpoint_fields(r)
    r2 = Runner(foam, st, rate=RATE, stride=0)
    r2.restore({k: cp[k] for k in cp if k != "state"}, cp["state"])
    a = r.advance(until=200.0)
    b = r2.advance(until=200.0)
    assert np.array_equal(r.pos, r2.pos) and r.time == r2.time
    assert np.array_equal(a["energy"], b["energy"])


def test_the_kept_forces_are_the_forces_at_the_positions(foam):
    """A refined step's end forces are kept for the next step: they must be those at the positions it moved to."""
    from simcore.forces import forces

    r = Runner(foam, IntegratorSettings(integrator="rkc", tol=1e-5, local_steps=True), rate=RATE)
    for _ in range(30):
        r.advance(steps=25)
        f = np.zeros_like(r.pos)
        forces(r.pos, r.radius, r.pi, r.pj, foam.L, foam.params.alpha, f)
        np.testing.assert_allclose(r.scheme.f, f, rtol=0, atol=1e-14)


def test_the_vector_pass_gives_the_scalar_passs_path():
    """With ``kernel='vector'`` the global step and the exact energies take the group kernels (another order of
    summation): the same path to round-off before anything rearranges."""
    s = build_system(SystemParams(n=20, phi=1.0, w=0.75, seed=1))
    equilibrate(s)
    runs = {}
    for kernel in ("vector", "scalar"):
        r = Runner(s, IntegratorSettings(integrator="rkc", tol=1e-5, local_steps=True, kernel=kernel), rate=RATE,
                   stride=0)
        r.advance(until=100.0)
        runs[kernel] = r
    assert type(runs["vector"].scheme).__name__ == "VectorLocalRKC"
    assert type(runs["scalar"].scheme).__name__ == "LocalRKC"
    assert np.abs(runs["vector"].pos - runs["scalar"].pos).max() < 1e-8


def test_the_default_takes_local_steps_in_a_slow_shear_from_24_x_24_without_frames():
    from simcore.settings import LOCAL_STEPS_MIN_BUBBLES as M, default_settings

    assert SystemParams(n=24).n_bulk == M and SystemParams(n=23).n_bulk < M
    assert default_settings(2, rate=1e-5, bubbles=M).local_steps
    assert not default_settings(2, rate=1e-5, bubbles=M - 1).local_steps
    assert not default_settings(2, rate=1e-5).local_steps  # the size not known
    assert not default_settings(2, rate=1e-5, bubbles=M, frames=True).local_steps
    assert not default_settings(2, rate=1e-5, bubbles=M, local_steps=False).local_steps
    assert default_settings(2, rate=1e-5, bubbles=100, local_steps=True).local_steps
    fast = default_settings(2, rate=1e-3, bubbles=M)
    assert fast.integrator == "trapezoid-jacobi" and not fast.local_steps
    assert not default_settings(2, protocol="step-strain", bubbles=M).local_steps
    assert not default_settings(2, rate=1e-5, dt=0.1, bubbles=M).local_steps  # a step asks for the fixed step


def test_a_30_x_30_shear_run_file_records_the_default_local_steps(tmp_path):
    from simcore import protocols, runfile

    params = SystemParams(n=30, phi=1.0, w=0.75, seed=0)
    protocols.steady_shear(tmp_path / "a.h5", params, rate=1e-5, strain=1e-5)
    protocols.steady_shear(tmp_path / "b.h5", params, rate=1e-5, strain=1e-5,
                           record=protocols.Recording(frame_every=5))
    assert runfile.read_parameters(tmp_path / "a.h5")["local_steps"]
    assert not runfile.read_parameters(tmp_path / "b.h5")["local_steps"]
