"""Analysis uses simcore's single definitions: the minimum image, the pair force, energy and stiffness.

Also: the modules of ``analysis`` import each other without a cycle, and
``analysis.plotting`` imports nothing from ``analysis``.
"""
import ast
import pathlib

import numpy as np
import pytest

from analysis.network import contact_forces, periodic_separation
from simcore.cells import build_pairs, min_image
from simcore.forces import energy, forces, forces_and_stiffness
from simcore.system import SystemParams, build_system

ANALYSIS = pathlib.Path(__file__).resolve().parent.parent / "analysis"


def test_periodic_separation_is_min_image_on_its_domain():
    L = 7.3
    rng = np.random.default_rng(0)
    d = rng.uniform(-1.5 * L, 1.5 * L, size=(500, 3))
    d[:6, 0] = [0.5 * L, -0.5 * L, 0.0, -0.0, 1.0 * L, -1.0 * L]
    d[:6, 2] = [-0.5 * L, 0.5 * L, 0.5 * L + 1e-12, -0.5 * L - 1e-12, 1.49 * L, -1.49 * L]
    out = periodic_separation(d, L)
    for a in (0, 2):
        ref = np.array([min_image(x, L) for x in d[:, a]])
        np.testing.assert_array_equal(out[:, a], ref)
    np.testing.assert_array_equal(out[:, 1], d[:, 1])  # the wall-normal axis is not periodic
    assert out[0, 0] == 0.5 * L and out[1, 0] == -0.5 * L
    assert np.all(np.abs(out[:, [0, 2]]) <= 0.5 * L)


def test_periodic_separation_reduces_any_magnitude():
    L = 3.1
    rng = np.random.default_rng(1)
    d = rng.uniform(-40 * L, 40 * L, size=(4, 50, 2))
    out = periodic_separation(d, L)
    assert out.shape == d.shape
    assert np.all(np.abs(out[..., 0]) <= 0.5 * L)
    k = (d[..., 0] - out[..., 0]) / L
    np.testing.assert_allclose(k, np.rint(k), atol=1e-12)
    np.testing.assert_allclose(out[..., 0], d[..., 0] - L * np.rint(d[..., 0] / L), atol=1e-12)
    np.testing.assert_array_equal(out[..., 1], d[..., 1])
    # ties stay at +-L/2 with their sign, as in min_image (L = 3: 2.5 L and L/2 are exact)
    ties = periodic_separation(np.array([[7.5, 1.0], [-7.5, 1.0]]), 3.0)
    np.testing.assert_array_equal(ties, [[1.5, 1.0], [-1.5, 1.0]])


@pytest.mark.parametrize("alpha", [2.0, 2.5, 1.5])
def test_contact_forces_agree_with_simcore_forces(alpha):
    s = build_system(SystemParams(n=10, phi=1.0, w=0.75, seed=11))
    pos, radius, L = s.pos, s.radius, s.L
    c = contact_forces(pos, radius, L, alpha)
    assert c["pi"].size > 0
    f = np.zeros_like(c["force_vector"], shape=pos.shape)
    np.add.at(f, c["pi"], c["force_vector"])
    np.add.at(f, c["pj"], -c["force_vector"])
    pi, pj = build_pairs(pos, radius, float(L), 0.0, np.zeros(pos.shape[0], np.int8))
    f_core = np.zeros_like(pos)
    e_core = forces(pos, radius, pi, pj, float(L), alpha, f_core)
    np.testing.assert_allclose(f, f_core, rtol=1e-12, atol=1e-14)
    assert c["energy"].sum() == pytest.approx(e_core, rel=1e-12)
    assert energy(pos, radius, pi, pj, float(L), alpha) == pytest.approx(c["energy"].sum(), rel=1e-12)
    np.testing.assert_allclose(np.linalg.norm(c["force_vector"], axis=1), c["force"], rtol=1e-12)
    # the normal stiffness is the stiffness block's u^T K u, and df/dxi of Eq. 1
    kb = np.zeros((pi.size, pos.shape[1], pos.shape[1]))
    contact = np.zeros(pi.size, np.bool_)
    forces_and_stiffness(pos, radius, pi, pj, float(L), alpha, np.zeros_like(pos), kb, contact)
    row = {(int(i), int(j)): k for k, (i, j) in enumerate(zip(pi, pj))}
    sel = np.array([row[(int(i), int(j))] for i, j in zip(c["pi"], c["pj"])])
    assert contact[sel].all() and contact.sum() == sel.size
    u = c["rij"] / np.linalg.norm(c["rij"], axis=1)[:, None]
    np.testing.assert_allclose(c["stiffness"], -np.einsum("ka,kab,kb->k", u, kb[sel], u), rtol=1e-12)
    S = radius[c["pi"]] + radius[c["pj"]]
    x = c["overlap"] / S
    np.testing.assert_allclose(c["stiffness"], (alpha - 1) / S * x ** (alpha - 2), rtol=1e-12)
    np.testing.assert_allclose(c["energy"], S / alpha * x**alpha, rtol=1e-12)


def test_contact_forces_do_not_depend_on_the_periodic_image():
    s = build_system(SystemParams(n=8, phi=1.0, w=0.75, seed=3))
    c = contact_forces(s.pos, s.radius, s.L)
    shifted = s.pos.copy()
    shifted[::2, 0] += 5 * s.L
    shifted[1::3, 0] -= 2 * s.L
    d = contact_forces(shifted, s.radius, s.L)
    oc, od = np.lexsort((c["pj"], c["pi"])), np.lexsort((d["pj"], d["pi"]))  # the cell order may differ
    np.testing.assert_array_equal(c["pi"][oc], d["pi"][od])
    np.testing.assert_array_equal(c["pj"][oc], d["pj"][od])
    for key in ("overlap", "force", "energy", "stiffness", "rij", "force_vector"):
        np.testing.assert_allclose(d[key][od], c[key][oc], rtol=1e-9, atol=1e-12)
    assert d["wrap"].sum() >= c["wrap"].sum()


def _imports(path):
    """The ``analysis`` modules one file imports (relative or absolute, anywhere in the file)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            parts = [p for p in (node.module or "").split(".") if p]
            if node.level == 0:
                if not parts or parts[0] != "analysis":
                    continue
                parts = parts[1:]
            elif node.level > 1:
                continue
            out.update([parts[0]] if parts else [a.name for a in node.names])
        elif isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                if parts[0] == "analysis":
                    out.add(parts[1] if len(parts) > 1 else "__init__")
    return out


def test_analysis_import_graph_has_no_cycle():
    modules = {p.stem for p in ANALYSIS.glob("*.py")}
    graph = {m: _imports(ANALYSIS / f"{m}.py") & modules for m in modules}
    assert graph["plotting"] == set()
    assert "plotting" in graph["network"] and "network" in graph["nonaffine"]
    state = {}

    def visit(m, stack):
        state[m] = "open"
        for n in sorted(graph[m] - {"__init__"}):
            assert state.get(n) != "open", f"import cycle: {' -> '.join(stack + [n])}"
            if n not in state:
                visit(n, stack + [n])
        state[m] = "done"

    for m in sorted(modules):
        if m not in state:
            visit(m, [m])
    text = (ANALYSIS / "plotting.py").read_text()
    assert "from ." not in text and "import analysis" not in text and "from analysis" not in text


def test_plot_packing_from_arrays_matches_its_simcore_fallback():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from analysis.lattices import lattice_packing
    from analysis.plotting import bond_segments, plot_packing

    pos, radius, role, L, H = lattice_packing(8, 6, jitter=0.01, rng=2)
    c = contact_forces(pos, radius, L, 2.5)
    a = plot_packing(pos, radius, role, L, H, alpha=2.5)
    b = plot_packing(pos, radius, role, L, H, pi=c["pi"], pj=c["pj"], rij=c["rij"], force=c["force"])
    la, lb = a.collections[-1], b.collections[-1]
    assert len(la.get_segments()) == len(lb.get_segments()) > c["pi"].size  # wrapped bonds drawn twice
    np.testing.assert_allclose(np.concatenate(la.get_segments()), np.concatenate(lb.get_segments()), atol=1e-12)
    np.testing.assert_allclose(la.get_linewidths(), lb.get_linewidths(), rtol=1e-12)
    segs, bond = bond_segments(pos, c["pi"], c["pj"], c["rij"], L)
    np.testing.assert_array_equal(np.flatnonzero(np.bincount(bond) == 2), np.flatnonzero(c["wrap"]))
    with pytest.raises(ValueError):
        plot_packing(pos, radius, role, L, H, pi=c["pi"])
    plt.close("all")
