"""Ramps: the level bookkeeping, onset/decay, seed statistics, and the noise re-injected at
every level (ramp.reinject_noise) so that the onset does not depend on how far the initial
noise has decayed."""
import h5py
import numpy as np
import pytest
from support import scene

from vibsand.errors import InputError
from vibsand.kernels.observe import OBS
from vibsand.scan.ramp import RampSpec, onset_decay, seed_stats, step_summary
from vibsand.scan.runner import run_group, run_scene
from vibsand.scan.scene import parse_scene, scene_text

# the ball drive below onset: every level must decay back to the noise
RAMP = scene(name="stable-ramp", periods=None, model__drive="ball", initial={"kind": "flat"}, seeds={"repeats": 2},
             parameters={"omega": 1.6, "D1": 0.37, "D2": 0.37, "B0": 0.45, "length": 20.0,
                         "grid": {"noise": [0.004, 0.01]}}, record=None, verdict__last=6,
             ramp={"gamma_min": 1.6, "gamma_max": 2.0, "step": 0.2, "dwell": 12, "down": False},
             numerics={"precision": "float64", "periods_per_launch": 6, "threads": 1})
STABLE = scene_text(RAMP)


def test_reinject_noise_defaults_on_and_is_validated():
    r = RampSpec.from_dict({"gamma_min": 2.0, "gamma_max": 3.0, "step": 0.5, "dwell": 4})
    assert r.reinject_noise is True
    r = RampSpec.from_dict({"gamma_min": 2.0, "gamma_max": 3.0, "step": 0.5, "dwell": 4, "reinject_noise": False})
    assert r.reinject_noise is False
    with pytest.raises(InputError) as e:
        RampSpec.from_dict({"gamma_min": 2.0, "gamma_max": 3.0, "step": 0.5, "dwell": 4, "reinject_noise": 1})
    assert e.value.field == "ramp.reinject_noise"


def _level_start_amp(text, tmp_path, name):
    out = tmp_path / f"{name}.h5"
    run_scene(parse_scene(text), out, progress=False)
    with h5py.File(out, "r") as f:
        amp = f["obs"][:, :, OBS["amp"]]
        noise = f["members/params/noise"][...]
        starts = f["ramp/level_start"][...]
    return amp, noise, starts


def test_every_level_starts_from_the_seeded_noise_again(tmp_path):
    """Below onset the noise decays within a level; with re-injection the first sample of
    every level is back at the noise's level (per member amplitude), without it it is not."""
    amp, noise, starts = _level_start_amp(STABLE, tmp_path, "on")
    off, _, _ = _level_start_amp(scene_text(scene(RAMP, ramp__reinject_noise=False)), tmp_path,
                                 "off")
    assert starts.size == 3
    for lev in (1, 2):
        k = starts[lev]
        # the end of the previous level has decayed far below the noise
        assert (amp[:, k - 1] < 0.05 * noise).all()
        # one period after the injection (the level's first sample) the short-wave part of the
        # noise has decayed, the rest is back near the noise amplitude ...
        assert (amp[:, k] > 0.1 * noise).all()
        # ... while without re-injection the layer is still the decayed remainder
        assert (off[:, k] < 0.05 * noise).all() and (amp[:, k] > 20 * off[:, k]).all()
    # level 0 is the same run either way
    np.testing.assert_array_equal(amp[:, : starts[1]], off[:, : starts[1]])


def test_reinjection_is_deterministic_and_batch_invariant(tmp_path):
    """A member run alone equals the same member of the scan (the noise amplitude splits the
    ensembles; the per-level draw depends only on the seed and the level)."""
    sc = parse_scene(STABLE)
    out = tmp_path / "all.h5"
    run_scene(sc, out, progress=False, batch_size=4)
    keys = sc.members.group_keys()
    with h5py.File(out, "r") as f:
        for i in (1, 2):
            alone = run_group(sc, keys[i], np.array([i]), "cpu")
            np.testing.assert_array_equal(alone.obs[0], f["obs"][i])
        # different seeds draw different noise
        assert not np.array_equal(f["obs"][0], f["obs"][1])


def test_onset_and_decay_from_flat_flags():
    g = (2.0, 2.5, 3.0, 2.5, 2.0)
    d = (1, 1, 1, -1, -1)
    flat = np.array([[1, 0, 0, 0, 1],    # onset 2.5, decay 2.0
                     [1, 1, 0, 0, 0],    # onset 3.0, no decay
                     [1, 1, 1, 1, 1]],   # never
                    dtype=bool)
    on, de = onset_decay(flat, g, d)
    np.testing.assert_array_equal(on, [2.5, 3.0, np.nan])
    np.testing.assert_array_equal(de, [2.0, np.nan, np.nan])
    st = seed_stats(on, de, np.array([0, 0, 1]), g)
    assert st["onset_count"].tolist() == [2, 0] and st["onset_mean"][0] == 2.75
    assert st["onset_hist"][0].tolist() == [0, 1, 1]


def test_step_summary_uses_the_last_periods_of_each_level():
    spec = RampSpec.from_dict({"gamma_min": 2.0, "gamma_max": 3.0, "levels": 2, "dwell": 4, "down": False})
    amp = np.array([[0.5, 0.5, 0.01, 0.02, 0.5, 0.5, 0.3, 0.4]])
    a, fl = step_summary(amp, spec, last=2, flat_amp=0.1)
    np.testing.assert_allclose(a, [[0.015, 0.35]])
    assert fl.tolist() == [[True, False]]
