"""Stored states: loading a member's final state, the built-in state, and the conservative remap."""
import h5py
import numpy as np
import pytest
from support import HD, run_text, text

from vibsand.errors import InputError
from vibsand.io.states import builtin_state_names, load_state, remap
from vibsand.sim.params import SPECS


def _tiny(path, geometry="radial", final=True):
    """Two members, still and kicked, of 16 cells for 6 periods."""
    model = {"geometry": geometry, "cells": 16, "effects": HD, "drive": "delta"}
    if geometry == "planar":
        model["boundary"] = "wall"
    run_text(text(name="tiny", periods=6, model=model, parameters={"length": 10.0, "table": {"v0": [0.0, 1.5]}},
                  initial={"noise": 0.05}, record={"final_state": final}, numerics={"threads": 1}, verdict__last=4),
             path)
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return _tiny(tmp_path_factory.mktemp("st") / "tiny.h5")


def _mass(h, length, geometry):
    n = h.size
    dx = length / n
    w = (np.arange(n) + 0.5) * dx * dx if geometry == "radial" else np.full(n, dx)
    return float(np.sum(h * w))


# --------------------------------------------------------------------------- load_state
def test_loaded_state_is_the_member_s_stored_final_state_and_parameters(tiny):
    st = load_state(tiny, member=1)
    with h5py.File(tiny, "r") as f:
        assert np.array_equal(st.h, f["final/h"][1, :16].astype(np.float64))
        assert np.array_equal(st.v, f["final/v"][1, :16].astype(np.float64))
        assert st.t == float(f["final/t"][1])
        assert st.params == {k: float(f["members/params"][k][1]) for k in SPECS}
    assert st.params["v0"] == 1.5 and st.cells == 16 and st.length == 10.0
    assert st.effects.geometry == "radial" and st.effects.boundary == "wall"
    assert st.effects.enabled == ("height_diffusion", "saturation", "advection")
    assert (st.drive, st.precision, st.member) == ("delta", "float32", 1)
    assert st.h.dtype == np.float64 and st.h.shape == (16,)


def test_select_picks_the_first_member_with_that_verdict(tiny):
    with h5py.File(tiny, "r") as f:
        names = [x.decode() if isinstance(x, bytes) else x for x in f.attrs["verdict_names"]]
        v = f["members/verdict"][...]
    want = names[int(v[0])]
    assert load_state(tiny, select=want).member == int(np.flatnonzero(v == v[0])[0])


def test_a_changed_state_has_a_different_digest(tiny):
    assert load_state(tiny, member=0).digest != load_state(tiny, member=1).digest
    assert load_state(tiny, member=1).digest == load_state(tiny, member=1).digest


@pytest.mark.parametrize("kw, field", [
    (dict(path="/no/such/file.h5"), "initial.file"),
    (dict(member=2), "initial.member"),
    (dict(member=-1), "initial.member"),
    (dict(member=1.5), "initial.member"),
    (dict(select="oscillon"), "initial.select"),
    (dict(select="round"), "initial.select"),
    (dict(member=0, select="flat"), "initial.select"),
])
def test_bad_state_requests_name_the_field(tiny, kw, field):
    path = kw.pop("path", tiny)
    with pytest.raises(InputError) as e:
        load_state(path, **kw)
    assert e.value.field == field


def test_a_file_without_final_states_is_refused(tmp_path):
    p = _tiny(tmp_path / "nofinal.h5", final=False)
    with pytest.raises(InputError, match="final") as e:
        load_state(p)
    assert e.value.field == "initial.file"


def test_a_file_that_is_not_a_vibsand_output_is_refused(tmp_path):
    p = tmp_path / "other.h5"
    with h5py.File(p, "w") as f:
        f["x"] = 1
    with pytest.raises(InputError, match="vibsand") as e:
        load_state(p)
    assert e.value.field == "initial.file"
    q = tmp_path / "text.h5"
    q.write_text("no hdf5")
    with pytest.raises(InputError):
        load_state(q)


def test_the_built_in_radial_oscillon_is_a_period_2_oscillon():
    assert "radial-oscillon" in builtin_state_names()
    st = load_state("radial-oscillon")
    assert st.source == "builtin:radial-oscillon"
    assert st.verdict == "oscillon"
    assert st.effects.geometry == "radial" and st.cells == 128 and st.length == 20.0
    assert st.precision == "float64"
    assert abs(st.params["gamma"] - 3.115026) < 1e-12
    # localized: flat (h = 1 to 1e-3) beyond half the radius, excited in the middle
    r = (np.arange(st.cells) + 0.5) * st.length / st.cells
    assert np.max(np.abs(st.h[r > 10] - 1.0)) < 1e-2
    assert np.ptp(st.h[r < 5]) > 0.3


# --------------------------------------------------------------------------- remap
@pytest.mark.parametrize("geometry", ["planar", "radial"])
@pytest.mark.parametrize("cells", [7, 64, 128, 256, 1000])
def test_remap_keeps_the_mass_to_round_off(rng, geometry, cells):
    h = 1.0 + 0.8 * rng.uniform(-1, 1, 128)
    v = rng.normal(size=128)
    h1, v1 = remap(h, v, length=20.0, geometry=geometry, cells=cells,
                   boundary="wall" if geometry == "radial" else "periodic")
    m0, m1 = _mass(h, 20.0, geometry), _mass(h1, 20.0, geometry)
    assert abs(m1 - m0) <= 1e-13 * m0
    assert h1.shape == v1.shape == (cells,)
    assert (h1 >= 0).all()


def test_remap_on_the_same_grid_returns_the_arrays_bit_for_bit(rng):
    h, v = 1.0 + 0.1 * rng.normal(size=64), rng.normal(size=64)
    h1, v1 = remap(h, v, length=5.0, geometry="radial", cells=64)
    assert h1.tobytes() == h.tobytes() and v1.tobytes() == v.tobytes()


def test_remap_keeps_the_wall_face_at_rest(rng):
    h, v = 1.0 + 0.1 * rng.normal(size=64), rng.normal(size=64)
    for geometry in ("planar", "radial"):
        _, v1 = remap(h, v, length=5.0, geometry=geometry, cells=96, boundary="wall")
        assert v1[-1] == 0.0


@pytest.mark.parametrize("geometry", ["planar", "radial"])
def test_remap_of_a_smooth_profile_converges_to_the_profile(geometry):
    L = 20.0
    prof = lambda x: 1.0 - 0.4 * np.exp(-(x / 3.0) ** 2)  # noqa: E731
    vel = lambda x: -np.sin(np.pi * x / L)  # noqa: E731
    errs = []
    for n0 in (64, 128):
        x0 = (np.arange(n0) + 0.5) * L / n0
        f0 = (np.arange(n0) + 1.0) * L / n0
        h1, v1 = remap(prof(x0), vel(f0), length=L, geometry=geometry, cells=3 * n0, boundary="wall")
        x1 = (np.arange(3 * n0) + 0.5) * L / (3 * n0)
        f1 = (np.arange(3 * n0) + 1.0) * L / (3 * n0)
        errs.append(np.max(np.abs(h1 - prof(x1))))
        assert np.max(np.abs(v1[:-1] - vel(f1[:-1]))) < 1e-2
    assert errs[1] < 0.5 * errs[0] and errs[1] < 2e-3


def test_remap_to_a_larger_domain_pads_with_the_outer_layer():
    h = np.linspace(0.5, 1.0, 32)
    v = np.ones(32)
    h1, v1 = remap(h, v, length=8.0, geometry="radial", cells=64, length_to=16.0)
    assert np.allclose(h1[40:], 1.0) and np.all(v1[33:] == 0.0)
    # the overlap keeps its mass
    assert abs(_mass(h1[:32], 8.0, "radial") - _mass(h, 8.0, "radial")) < 1e-12


def test_the_state_s_parameter_table_restarts_it_exactly(tiny):
    from vibsand.sim.solver import Ensemble

    st = load_state(tiny, member=1)
    t = st.table(2, noise=0.0)
    assert t.size == 2 and float(t["v0"][1]) == 1.5 and float(t["noise"][0]) == 0.0
    h, v = st.remapped(st.cells)
    assert h is st.h and v is st.v
    ens = Ensemble(t, effects=st.effects, n_cells=st.cells, drive=st.drive, precision=st.precision, ic="given",
                   initial=(np.stack([h, h]), np.stack([v, v])))
    h0, v0 = ens.state()
    assert np.array_equal(h0[0], st.h.astype(np.float32)) and np.array_equal(v0[1], st.v.astype(np.float32))
