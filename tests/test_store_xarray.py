"""vibsand.io.store: a run's HDF5 file opens in xarray with named dimensions, coordinates, units
and str strings, through the h5netcdf engine and through vibsand.open."""
from __future__ import annotations

import numpy as np
import pytest

xr = pytest.importorskip("xarray", reason="needs the [xarray] extra (xarray, h5netcdf)")
pytest.importorskip("h5netcdf", reason="needs the [xarray] extra (xarray, h5netcdf)")

from support import run_text, text  # noqa: E402

import vibsand  # noqa: E402
from vibsand.scan.runner import run_scene  # noqa: E402
from vibsand.scan.scene import load_scene  # noqa: E402


@pytest.fixture(scope="module")
def default_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("layout") / "default.h5"
    run_scene(load_scene(None), out, progress=False)
    return out


def small(tmp_path, geometry="planar", boundary="periodic", lengths=(40.0,)):
    """Members of one effect on 16 cells, one a length, snapshots every 2 periods."""
    out = tmp_path / f"{geometry}.h5"
    run_text(text(name="small", periods=8, model={"geometry": geometry, "boundary": boundary, "cells": 16,
                                                  "effects": ["saturation"], "drive": "delta"},
                  parameters={"v0": 0.3, "D1": 0.3, "D2": 0.3, "grid": {"length": list(lengths)}}, initial=None,
                  numerics={"periods_per_launch": 4}, verdict__last=4), out)
    return out


def test_default_scene_opens_in_xarray_with_member_period_and_x_coordinates(default_file):
    with xr.open_dataset(default_file, engine="h5netcdf") as ds:
        grid = "r" if "r" in ds.dims else "x"
        assert {"member", "period", "observable", grid} <= set(ds.dims)
        assert ds["obs"].dims == ("member", "period", "observable")
        n_members, n_periods = ds["obs"].shape[:2]
        np.testing.assert_array_equal(ds["member"].values, np.arange(n_members))
        np.testing.assert_array_equal(ds["period"].values, np.arange(n_periods))
        assert ds["observable"].values[1] == "amp" and isinstance(ds["observable"].values[1], str)
        x = ds[grid].values
        assert ds[grid].attrs["units"] == "h0" and np.all(np.diff(x) > 0)
        np.testing.assert_allclose(np.diff(x), x[0] * 2)              # cell centres (i + 1/2) dx
        amp = ds["obs"].sel(observable="amp").values
        assert np.isfinite(amp).all() and (amp >= 0).all()
    with xr.open_dataset(default_file, engine="h5netcdf", group="snapshots") as sn:
        assert sn["h"].dims == ("member", "period", grid) and sn["h"].attrs["units"] == "h0"
        assert sn["v"].dims[-1] == f"{grid}_face"
        assert (np.diff(sn["period"].values) > 0).all()


def test_vibsand_open_gives_members_params_verdicts_and_observables(default_file):
    ds = vibsand.open(default_file)
    m = ds.sizes["member"]
    assert m == load_scene(None).members.size and ds["gamma"].dims == ("member",) and ds["gamma"].attrs["units"] == "1"
    assert list(ds["verdict"].values) == ["oscillon", "flat"]     # the default scene: the oscillon beside a flat start
    assert all(isinstance(v, str) for v in ds["verdict"].values)
    assert ds["amp"].dims == ("member", "period") and ds["amp"].attrs["units"] == "h0"
    np.testing.assert_array_equal(ds["amp"].values, ds["obs"].sel(observable="amp").values)
    assert ds["h"].dims[0] == "member" and np.isfinite(ds["h"].values).all()
    assert ds.attrs["scene_name"] == "default"
    # the verdict of a member is the one the file holds
    import h5py

    with h5py.File(default_file, "r") as f:
        np.testing.assert_array_equal(ds["verdict_code"].values, f["members/verdict"][...])


def test_structural_strings_come_back_as_str(tmp_path):
    with xr.open_dataset(small(tmp_path), engine="h5netcdf", group="members") as g:
        assert [type(s) for s in g["geometry"].values] == [str]
        assert g["geometry"].values[0] == "planar"


def test_radial_layers_have_an_r_coordinate(tmp_path):
    with xr.open_dataset(small(tmp_path, "radial", "wall", (20.0,)), engine="h5netcdf") as ds:
        assert "r" in ds.dims and "x" not in ds.dims
        np.testing.assert_allclose(ds["r"].values[:2], [20 / 32, 3 * 20 / 32])


def test_members_of_different_lengths_get_x_as_a_fraction_of_their_length(tmp_path):
    out = small(tmp_path, lengths=(20.0, 40.0))
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert ds["x"].attrs["units"] == "L"
        np.testing.assert_allclose(ds["x"].values[[0, -1]], [0.5 / 16, 15.5 / 16])
    assert list(vibsand.open(out)["length"].values) == [20.0, 40.0]


def test_vibsand_open_names_a_file_that_is_not_vibsand_output(tmp_path):
    from vibsand.errors import InputError

    p = tmp_path / "other.h5"
    import h5py

    with h5py.File(p, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(InputError, match="not a vibsand output"):
        vibsand.open(p)
