"""The vector passes (simcore.accel.pairpass, simcore.accel.bubblepass) against the scalar pass along whole trajectories.

They evaluate the same forces, blocks and energy with sums in different
orders or with fused multiply-adds (the group kernels add in the scalar
pass's order but fuse products into the sums, and seed their 1/r in float32
before two float64 Newton steps), so trajectories agree to round-off over a few hundred steps (the
dynamics are dissipative: differences do not grow at these strains), and the
recorded series, extrema included, agree to the same precision.
"""
import numpy as np
import pytest

from simcore.integrate import IntegratorSettings, Runner
from simcore.minimize import equilibrate
from simcore.system import SystemParams, build_system


@pytest.fixture(scope="module")
def foam():
    s = build_system(SystemParams(n=10, phi=0.95, w=0.75, seed=4))
    equilibrate(s)
    return s


@pytest.mark.parametrize("integrator", ["euler", "trapezoid-block", "trapezoid-jacobi"])
def test_vector_and_scalar_trajectories_agree(foam, integrator):
    out = {}
    for kernel in ("vector", "scalar"):
        r = Runner(foam, IntegratorSettings(integrator=integrator, dt=0.1, kernel=kernel), rate=2e-3, stride=1,
                   extrema=False)
        rec = r.advance(steps=400)
        vals = np.column_stack([rec["time"], rec["strain"], rec["energy"], rec["stress"], rec["pressure"]])
        out[kernel] = (r.unwrapped().copy(), vals, r.rebuilds)
    (pv, vv, rv), (ps, vs, rs) = out["vector"], out["scalar"]
    assert rv == rs and rv > 0  # the list was rebuilt along the way, at the same steps
    scale = np.abs(ps).max()
    assert np.abs(pv - ps).max() <= 1e-12 * scale
    # E, sigma, P at every step
    for col in (2, 3, 4):
        ref = np.abs(vs[:, col]).max()
        assert np.abs(vv[:, col] - vs[:, col]).max() <= 1e-11 * ref, col
    # they do differ somewhere: the two kernels really are two implementations (the group kernels add each
    # bubble's terms in the scalar pass's order, but with fused multiply-adds)
    assert not np.array_equal(pv, ps)


def test_vector_kernel_same_seed_same_bits(foam):
    runs = []
    for _ in range(2):
        r = Runner(foam, IntegratorSettings(integrator="trapezoid-jacobi", dt=0.1), rate=1e-3, stride=7)
        rec = r.advance(steps=300)
        runs.append((r.unwrapped().copy(), np.column_stack([rec["step"], rec["energy"], rec["stress"]])))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_kernel_setting_is_validated():
    with pytest.raises(ValueError, match="kernel"):
        IntegratorSettings(kernel="simd")


@pytest.mark.parametrize("integrator", ["euler", "trapezoid-block", "trapezoid-jacobi"])
def test_blowup_leaves_the_state_of_the_failing_step(foam, integrator):
    """The vector step writes into a second position buffer and swaps the two; every exit hands the current
    one back.  After a blow-up at step k the Runner holds state k whatever the chunking (one chunk of k steps,
    or k - 1 and then 1: the buffers' parities differ), and state k is not state k - 1."""
    from simcore.integrate import BlowUpError

    settings = IntegratorSettings(integrator=integrator, dt=4.0, kernel="vector", stability="off")
    r = Runner(foam, settings, rate=1e-2, stride=1)
    with pytest.raises(BlowUpError) as info:
        r.advance(steps=500)
    k = info.value.step
    assert k > 1 and r.step == k
    np.testing.assert_array_equal(info.value.partial["step"], np.arange(k))  # nothing recorded is lost
    b = Runner(foam, settings, rate=1e-2, stride=1)
    b.advance(steps=k - 1)
    before = b.pos.copy()
    with pytest.raises(BlowUpError) as again:
        b.advance(steps=10)
    assert again.value.step == k
    np.testing.assert_array_equal(r.pos, b.pos)
    assert np.isfinite(r.pos).all() and not np.array_equal(r.pos, before)
