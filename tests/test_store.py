"""The HDF5 file: documented layout, chunked and compressed, never overwritten without
--overwrite, a different scene or device is refused, unwritable paths are clean errors."""
import h5py
import numpy as np
import pytest
from support import run_text, scene

from vibsand.errors import InputError
from vibsand.io.store import effect_mask, mask_effects, open_output
from vibsand.kernels.observe import NOBS, OBS_NAMES
from vibsand.scan.runner import run_scene
from vibsand.scan.scene import parse_scene, scene_text
from vibsand.sim.params import SPECS

STORE = scene(name="store", parameters__grid={"v0": [0.2, 0.4, 0.6]}, record__snapshot_every=None)
TEXT = scene_text(STORE)


@pytest.fixture(scope="module")
def done_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("store") / "out.h5"
    run_text(TEXT, out)
    return out


def test_layout_matches_docs(done_file):
    m, p = 3, 12
    with h5py.File(done_file, "r") as f:
        assert f.attrs["format"] == "vibsand-scan" and f.attrs["format_version"] == 3
        assert list(f.attrs["obs_names"]) == list(OBS_NAMES)
        obs = f["obs"]
        assert obs.shape == (m, p, NOBS) and obs.dtype == np.float64
        assert obs.chunks == (1, p, NOBS) and obs.compression == "gzip"
        import h5py as _h5

        def chunked(name, obj):
            if isinstance(obj, _h5.Dataset) and obj.chunks is not None:
                assert obj.fletcher32, name            # every chunked dataset carries a checksum
        f.visititems(chunked)
        assert f["members/digest"].shape == (m,) and f["members/digest"].dtype == np.uint64
        assert (f["members/digest"][...] != 0).all()   # every done member has its digest
        assert f["snapshots/h"].shape == (m, p, 32) and f["snapshots/h"].compression == "gzip"
        assert f["snapshots/h"].dtype == np.float32
        assert f["final/h"].shape == (m, 32) and f["final/t"].shape == (m,)
        for name in SPECS:
            assert f[f"members/params/{name}"].shape == (m,)
            assert f[f"members/params/{name}"].attrs["unit"] == SPECS[name].unit
        for name in ("seed", "point", "repeat", "round", "cells", "effects", "geometry", "boundary", "drive",
                     "precision", "ic_kind", "group", "done", "status", "steps", "verdict"):
            assert f[f"members/{name}"].shape == (m,), name
        assert (f["members/round"][...] == 0).all() and "refine" not in f.attrs
        assert f["obs"].maxshape == f["obs"].shape   # fixed size without [refine]
        assert mask_effects(f["members/effects"][0]) == ("saturation", "advection")
        np.testing.assert_array_equal(f["members/params/v0"][...], [0.2, 0.4, 0.6])
        np.testing.assert_array_equal(f["periods"][...], np.arange(p))
        # obs t column: sample k at (k + 1) T
        T = 2 * np.pi / f["members/params/omega"][0]
        np.testing.assert_allclose(f["obs"][0, :, 0], (np.arange(p) + 1) * T, rtol=1e-12)


def test_effect_mask_roundtrip():
    for eff in [(), ("repose",), ("height_diffusion", "contact", "advection")]:
        assert mask_effects(effect_mask(eff)) == eff


def test_existing_output_of_another_scene_is_refused_and_untouched(done_file):
    before = done_file.read_bytes()
    other = parse_scene(scene_text(scene(STORE, parameters__grid__v0=[0.2, 0.4, 0.7])))
    with pytest.raises(InputError) as e:
        run_scene(other, done_file, progress=False)
    assert "different scene" in str(e.value) and "--overwrite" in str(e.value)
    assert done_file.read_bytes() == before


def test_overwrite_replaces(done_file, tmp_path):
    import shutil

    out = tmp_path / "o.h5"
    shutil.copy(done_file, out)
    other = parse_scene(scene_text(scene(STORE, parameters__grid__v0=[0.2, 0.4])))
    s = run_scene(other, out, progress=False, overwrite=True)
    assert s.complete and s.n_run == 2
    with h5py.File(out, "r") as f:
        assert f.attrs["n_members"] == 2


def test_foreign_file_is_never_overwritten(tmp_path):
    out = tmp_path / "precious.h5"
    out.write_bytes(b"not an hdf5 file")
    with pytest.raises(InputError) as e:
        run_scene(parse_scene(TEXT), out, progress=False)
    assert "--overwrite" in str(e.value)
    assert out.read_bytes() == b"not an hdf5 file"
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = 1
    with pytest.raises(InputError) as e:
        run_scene(parse_scene(TEXT), tmp_path / "other.h5", progress=False)
    assert "not a vibsand output" in str(e.value)


def test_resume_on_another_device_is_refused(done_file, tmp_path):
    import shutil

    out = tmp_path / "dev.h5"
    shutil.copy(done_file, out)
    with h5py.File(out, "r+") as f:
        f.attrs["device"] = "cuda:0"
    with pytest.raises(InputError) as e:
        open_output(out, parse_scene(TEXT), "cpu")
    assert e.value.field == "--device"


@pytest.mark.parametrize("where", ["missing_dir", "file_as_dir", "is_dir"])
def test_unwritable_paths_are_clean_errors(tmp_path, where):
    (tmp_path / "afile").write_text("x")
    path = {"missing_dir": tmp_path / "no" / "such" / "out.h5", "file_as_dir": tmp_path / "afile" / "out.h5",
            "is_dir": tmp_path}[where]
    with pytest.raises(InputError) as e:
        run_scene(parse_scene(TEXT), path, progress=False)
    assert e.value.field == "output"
    assert not list(tmp_path.glob(".*.tmp-*"))


def test_no_member_is_done_before_its_data(tmp_path, monkeypatch):
    """Fail the write of the second batch: the first batch stays done, the second is not."""
    from vibsand.io import store as store_mod
    from vibsand.io.store import StoreError

    calls = {"n": 0}
    orig = store_mod.Store.write_batch

    def flaky(self, idx, res):
        calls["n"] += 1
        if calls["n"] == 2:
            raise StoreError("disk full (simulated)")
        return orig(self, idx, res)

    monkeypatch.setattr(store_mod.Store, "write_batch", flaky)
    out = tmp_path / "full.h5"
    with pytest.raises(StoreError):
        run_scene(parse_scene(TEXT), out, progress=False)
    with h5py.File(out, "r") as f:
        np.testing.assert_array_equal(f["members/done"][...], [1, 1, 0])
        assert np.isnan(f["obs"][2]).all() and np.isfinite(f["obs"][:2]).all()
    monkeypatch.setattr(store_mod.Store, "write_batch", orig)
    s = run_scene(parse_scene(TEXT), out, progress=False)
    assert s.complete and s.n_done_before == 2


def test_differing_datasets_sees_one_flipped_bit_and_nan_payloads(tmp_path):
    import h5py

    from vibsand.io.store import differing_datasets

    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    x = np.array([1.0, np.nan, 3.0])
    for p in (a, b):
        with h5py.File(p, "w") as f:
            f["g/x"] = x
            f["n"] = np.arange(3)
    assert differing_datasets(a, b) == []
    with h5py.File(b, "r+") as f:
        y = f["g/x"][...]
        y.view(np.uint64)[0] ^= 1            # one ulp
        f["g/x"][...] = y
        f["extra"] = 0
    assert differing_datasets(a, b) == ["extra", "g/x"]
