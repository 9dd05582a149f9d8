"""The Python API refuses, before any work, inputs it cannot run as asked (a Python user's review)."""
from __future__ import annotations

import dataclasses
import math

import pytest

from simcore import protocols, stress
from simcore.minimize import FireSettings, equilibrate
from simcore.protocols import Recording
from simcore.runner import Geometry, Runner
from simcore.settings import IntegratorSettings, default_settings
from simcore.stress import RampSettings
from simcore.system import SystemParams, build_system


@pytest.fixture(scope="module")
def system():
    s = build_system(SystemParams(n=6, seed=1))
    equilibrate(s)
    return s


@pytest.mark.parametrize("request_", [dict(until=math.nan), dict(until=-1.0), dict(steps=-5), dict(steps=2.5),
                                      dict(until="10")])
def test_advance_refuses_a_request_it_cannot_meet(system, request_):
    r = Runner(system, IntegratorSettings(), rate=1e-3)
    with pytest.raises(ValueError):
        r.advance(**request_)  # until=nan looped for ever
    assert r.step == 0


def _altered(system, **arrays):
    s = build_system(system.params)
    s.pos[:] = system.pos
    for name, (index, value) in arrays.items():
        getattr(s, name)[index] = value
    return s


@pytest.mark.parametrize("change", [dict(radius=(0, math.nan)), dict(radius=(0, -1.0)), dict(role=(0, 5)),
                                    dict(pos=(0, math.nan))])
def test_the_runner_refuses_a_system_it_cannot_run(system, change):
    with pytest.raises(ValueError):
        Runner(_altered(system, **change), IntegratorSettings(), rate=1e-3)


def test_the_runner_refuses_a_foreign_geometry_a_bubble_outside_the_walls_and_bad_numbers(system):
    g = Geometry.of(system)
    for bad in (dataclasses.replace(g, n_bulk=g.n_bulk - 2), dataclasses.replace(g, L=math.nan)):
        with pytest.raises(ValueError):
            Runner(system, IntegratorSettings(), rate=1e-3, geometry=bad)
    with pytest.raises(ValueError, match="outside the walls"):
        Runner(_altered(system, pos=((0, 1), -5.0)), IntegratorSettings(), rate=1e-3)
    for kw in (dict(strain0=math.nan), dict(e_wall=math.inf), dict(stride=-1), dict(frame_every=2.5)):
        with pytest.raises(ValueError):
            Runner(system, IntegratorSettings(), rate=1e-3, **kw)


def test_a_channel_too_narrow_for_its_bulk_is_refused_at_equilibration():
    s = build_system(SystemParams(n=12, seed=3, h_over_l=0.3))
    with pytest.raises(ValueError, match="left the channel"):
        equilibrate(s)


@pytest.mark.parametrize("make", [
    lambda: RampSettings(dt=-0.1), lambda: RampSettings(method="foo"), lambda: FireSettings(ftol=-1.0),
    lambda: FireSettings(dt0=-1.0), lambda: FireSettings(ftol=math.nan), lambda: Recording(stride=1.5),
    lambda: Recording(stride=math.nan), lambda: Recording(points_per_decade=0),
    lambda: IntegratorSettings(integrator="rkc", dt=1.0, dt_max=0.1),
    lambda: default_settings(2, rate=1e-3, tol=1e-3),  # the fixed step would ignore the tolerance
])
def test_settings_objects_refuse_values_they_cannot_use(make):
    with pytest.raises(ValueError):
        make()


def test_the_protocols_name_what_is_wrong_before_any_work(tmp_path):
    p = SystemParams(n=6, seed=3)
    with pytest.raises(ValueError, match="gamma"):
        protocols.step_strain(tmp_path / "s.h5", p, gamma=0.0)
    with pytest.raises(ValueError, match="signs"):
        stress.stress_ramp(tmp_path / "r.h5", p, signs=(math.nan,))
    with pytest.raises(ValueError, match="strain_max"):
        stress.stress_flow(tmp_path / "f.h5", p, stress=0.02, t_end=10.0, strain_max=math.nan)
    assert not any(tmp_path.iterdir())


def test_system_numbers_are_float64_and_booleans_are_no_numbers():
    import numpy as np

    p = SystemParams(n=6, phi=np.float32(0.9))
    assert type(p.phi) is float and p.phi == float(np.float32(0.9))
    for kw in (dict(phi=True), dict(seed=True), dict(dim=2.0)):
        with pytest.raises(ValueError):
            SystemParams(n=6, **kw)
    with pytest.raises(ValueError, match="protocol"):
        default_settings(2, protocol="foo")
