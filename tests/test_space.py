"""Parameter spaces produce the documented members, deterministically."""
import numpy as np
import pytest

from vibsand.errors import InputError
from vibsand.scan.space import SeedSpec, build_members, parse_seeds, parse_space
from vibsand.sim.params import SPECS

STRUCT = {"cells": 32, "effects": (), "geometry": "planar", "boundary": "periodic", "drive": "delta",
          "precision": "float32", "ic_kind": "flat"}


def members(params, seeds=None):
    base, space = parse_space(params)
    return build_members(base, space, parse_seeds(seeds or {}), STRUCT)


def test_grid_is_the_cartesian_product_first_axis_slowest():
    m = members({"omega": 1.5, "grid": {"gamma": [2.0, 2.5, 3.0], "eta": [1.0, 4.0]}})
    assert m.size == 6
    np.testing.assert_array_equal(m.params["gamma"], [2.0, 2.0, 2.5, 2.5, 3.0, 3.0])
    np.testing.assert_array_equal(m.params["eta"], [1.0, 4.0] * 3)
    np.testing.assert_array_equal(m.params["omega"], np.full(6, 1.5))
    np.testing.assert_array_equal(m.params["B0"], np.full(6, SPECS["B0"].default))
    assert m.varying == ["gamma", "eta"]


def test_grid_ranges_are_linspace_and_geomspace_with_exact_ends():
    m = members({"grid": {"gamma": {"start": 2.0, "stop": 3.0, "num": 5}}})
    np.testing.assert_allclose(m.params["gamma"], np.linspace(2.0, 3.0, 5), rtol=0, atol=1e-15)
    assert m.params["gamma"][-1] == 3.0
    m = members({"grid": {"D1": {"start": 0.01, "stop": 1.0, "num": 3, "log": True}}})
    np.testing.assert_allclose(m.params["D1"], [0.01, 0.1, 1.0])
    assert m.params["D1"][0] == 0.01 and m.params["D1"][-1] == 1.0


def test_table_rows_times_grid_times_repeats_in_documented_order():
    m = members({"grid": {"gamma": [2.0, 3.0]}, "table": {"D1": [0.1, 0.2, 0.3], "D2": [1.0, 2.0, 3.0]}},
                {"repeats": 2, "base": 100})
    assert m.size == 2 * 3 * 2
    np.testing.assert_array_equal(m.params["gamma"], [2.0] * 6 + [3.0] * 6)
    np.testing.assert_array_equal(m.params["D1"], [0.1, 0.1, 0.2, 0.2, 0.3, 0.3] * 2)
    np.testing.assert_array_equal(m.params["D2"] / m.params["D1"], np.full(12, 10.0))
    np.testing.assert_array_equal(m.repeat, [0, 1] * 6)
    np.testing.assert_array_equal(m.point, np.repeat(np.arange(6), 2))
    np.testing.assert_array_equal(m.seeds, 100 + np.arange(12))  # mode "member": all distinct


def test_repeat_mode_shares_seeds_across_points():
    m = members({"grid": {"gamma": [2.0, 3.0, 4.0]}}, {"repeats": 3, "base": 7, "mode": "repeat"})
    np.testing.assert_array_equal(m.seeds, [7, 8, 9] * 3)


@pytest.mark.parametrize("method", ["uniform", "loguniform", "lhs"])
def test_random_sampling_is_deterministic_and_in_range(method):
    spec = {"random": {"method": method, "samples": 50, "seed": 3, "eta": [0.5, 8.0], "v_f": [0.1, 0.9]}}
    a, b = members(spec), members(spec)
    np.testing.assert_array_equal(a.params["eta"], b.params["eta"])
    np.testing.assert_array_equal(a.params["v_f"], b.params["v_f"])
    assert (a.params["eta"] >= 0.5).all() and (a.params["eta"] <= 8.0).all()
    assert (a.params["v_f"] >= 0.1).all() and (a.params["v_f"] <= 0.9).all()
    spec["random"]["seed"] = 4
    c = members(spec)
    assert not np.array_equal(a.params["eta"], c.params["eta"])


def test_loguniform_is_uniform_in_log():
    m = members({"random": {"method": "loguniform", "samples": 4000, "seed": 1, "D1": [0.001, 10.0]}})
    z = np.log10(m.params["D1"])
    counts = np.histogram(z, bins=4, range=(-3, 1))[0]
    assert counts.min() > 850 and counts.max() < 1150  # each decade ~1000


@pytest.mark.parametrize("n", [1, 7, 64])
def test_lhs_has_one_sample_per_stratum_per_dimension(n):
    m = members({"random": {"method": "lhs", "samples": n, "seed": 11, "eta": [1.0, 5.0],
                            "D1": {"lo": 0.01, "hi": 1.0, "log": True}, "B1": [0.0, 20.0]}})
    for name, lo, hi, log in (("eta", 1.0, 5.0, False), ("D1", 0.01, 1.0, True), ("B1", 0.0, 20.0, False)):
        x = m.params[name]
        u = (np.log(x) - np.log(lo)) / (np.log(hi) - np.log(lo)) if log else (x - lo) / (hi - lo)
        strata = np.floor(np.clip(u, 0, 1 - 1e-12) * n).astype(int)
        assert sorted(strata.tolist()) == list(range(n)), name


def test_latin_hypercube_puts_one_point_in_every_stratum_of_every_axis_and_follows_the_generator():
    from vibsand.scan.space import latin_hypercube

    u = latin_hypercube(np.random.default_rng(3), 50, 4)
    assert u.shape == (50, 4) and np.all((u >= 0) & (u < 1))
    for j in range(4):
        assert sorted(np.floor(u[:, j] * 50).astype(int).tolist()) == list(range(50))
    assert np.array_equal(u, latin_hypercube(np.random.default_rng(3), 50, 4))
    assert not np.array_equal(u, latin_hypercube(np.random.default_rng(4), 50, 4))


def test_lhs_is_not_uniform_sampling():
    # uniform sampling of 64 points virtually never fills all 64 strata: the LHS test above can fail
    m = members({"random": {"method": "uniform", "samples": 64, "seed": 11, "eta": [1.0, 5.0]}})
    strata = np.floor((m.params["eta"] - 1.0) / 4.0 * 64).astype(int)
    assert len(set(strata.tolist())) < 64


def test_structural_axes_in_a_grid():
    m = members({"grid": {"cells": [32, 64], "effects": ["none", ["repose", "saturation"]]}})
    assert list(m.structural["cells"]) == [32, 32, 64, 64]
    assert list(m.structural["effects"]) == [(), ("repose", "saturation"), (), ("repose", "saturation")]
    assert len(set(m.group_keys())) == 4


@pytest.mark.parametrize("params,field", [
    ({"grid": {"gamma": [2.0, 2.5, 9.0]}}, "parameters.grid.gamma[2]"),
    ({"grid": {"gamma": []}}, "parameters.grid.gamma"),
    ({"grid": {"gammma": [2.0]}}, "parameters.grid.gammma"),
    ({"gamma": 2.0, "grid": {"gamma": [2.0]}}, "parameters.grid"),
    ({"grid": {"gamma": [2.0]}, "table": {"gamma": [2.0]}}, "parameters.table"),
    ({"table": {"D1": [0.1, 0.2], "D2": [0.1]}}, "parameters.table.D2"),
    ({"table": {"D1": [0.1, -0.2]}}, "parameters.table.D1[1]"),
    ({"random": {"method": "lhs", "samples": 4, "eta": [3.0, 1.0]}}, "parameters.random.eta[1]"),
    ({"random": {"method": "sobol", "samples": 4, "eta": [1.0, 3.0]}}, "parameters.random.method"),
    ({"random": {"method": "lhs", "eta": [1.0, 3.0]}}, "parameters.random.samples"),
    ({"random": {"method": "lhs", "samples": 4, "cells": [8, 64]}}, "parameters.random.cells"),
    ({"random": {"method": "loguniform", "samples": 4, "B1": [0.0, 3.0]}}, "parameters.random.B1[0]"),
    ({"grid": {"omega": {"start": 1.0, "stop": 2.0}}}, "parameters.grid.omega.num"),
    ({"grid": {"effects": [["repose", "bogus"]]}}, "parameters.grid.effects[0][1]"),
    ({"D1": True}, "parameters.D1"),
    ({"D2": "0.1"}, "parameters.D2"),
])
def test_bad_spaces_name_the_field(params, field):
    with pytest.raises(InputError) as e:
        members(params)
    assert e.value.field == field


def test_too_many_members_is_refused_before_allocating():
    with pytest.raises(InputError):
        members({"grid": {"gamma": {"start": 1, "stop": 2, "num": 1000}, "omega": {"start": 1, "stop": 2, "num": 1000},
                          "eta": {"start": 1, "stop": 2, "num": 1000}}})


def test_seed_spec_validation():
    assert parse_seeds({}) == SeedSpec()
    with pytest.raises(InputError) as e:
        parse_seeds({"base": -1})
    assert e.value.field == "seeds.base"
    with pytest.raises(InputError) as e:
        members({"grid": {"gamma": [1.0, 2.0]}}, {"base": 2**31 - 1})
    assert e.value.field == "seeds.base"
