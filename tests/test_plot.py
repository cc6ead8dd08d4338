"""`vibsand plot` writes the documented PNGs for a single run, a scan and a ramp."""
import pytest
from support import HD_BASE, HYSTERESIS, scene, text

from vibsand.cli.main import main
from vibsand.errors import InputError
from vibsand.scan.runner import run_scene
from vibsand.scan.scene import parse_scene, scene_text
from vibsand.viz.plot import plot_file

PLOT = scene(HD_BASE, name="plotscan", parameters__grid={"v0": [0.5, 1.5], "omega": [1.4, 1.6]},
             record={"snapshots": True}, numerics={"periods_per_launch": 6, "threads": 1})
SCAN = scene_text(PLOT)


def is_png(p):
    return p.exists() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 2000


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    out = tmp_path_factory.mktemp("plot") / "scan.h5"
    run_scene(parse_scene(SCAN), out, progress=False)
    return out


def test_plot_writes_spacetime_profiles_amplitude_and_map(scan, tmp_path, capsys):
    assert main(["plot", str(scan), "-o", str(tmp_path / "figs"), "--member", "3"]) == 0
    printed = capsys.readouterr().out.split()
    names = {p.split("/")[-1] for p in printed}
    assert names == {"amplitude.png", "spacetime.png", "profiles.png", "map.png"}
    for n in names:
        assert is_png(tmp_path / "figs" / n)


def test_map_axes_can_be_chosen_and_bad_ones_are_refused(scan, tmp_path):
    paths = plot_file(scan, tmp_path / "a", x="v0", y="omega")
    assert any(p.name == "map.png" for p in paths)
    with pytest.raises(InputError):
        plot_file(scan, tmp_path / "b", x="bogus")


def test_bad_plot_inputs_exit_2(scan, tmp_path, capsys):
    assert main(["plot", str(tmp_path / "missing.h5")]) == 2
    assert main(["plot", str(scan), "--member", "99"]) == 2
    (tmp_path / "x.h5").write_bytes(b"junk")
    assert main(["plot", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert err.count("vibsand: error:") == 3 and "Traceback" not in err


@pytest.mark.heavy
def test_ramp_file_gets_the_loop_and_histograms(tmp_path):
    ramp = text(HYSTERESIS, name="plotramp", seeds={"repeats": 2}, numerics__periods_per_launch=5, verdict={"last": 5},
                ramp={"gamma_min": 2.4, "gamma_max": 3.0, "step": 0.3, "dwell": 5})
    out = tmp_path / "ramp.h5"
    run_scene(parse_scene(ramp), out, progress=False)
    paths = plot_file(out, tmp_path / "figs")
    names = {p.name for p in paths}
    assert {"hysteresis.png", "onset_decay.png", "amplitude.png"} <= names
    assert "spacetime.png" not in names  # no snapshots were stored
    for p in paths:
        assert is_png(p)


SCAN1D = scene_text(scene(PLOT, parameters__grid={"v0": [0.2, 0.5, 1.5]}, seeds={"repeats": 2}))


def test_scan_with_one_varying_parameter_is_drawn_against_it_not_as_a_map_over_seeds(tmp_path):
    out = tmp_path / "s1.h5"
    run_scene(parse_scene(SCAN1D), out, progress=False)
    names = {p.name for p in plot_file(out, tmp_path / "figs")}
    assert "scan.png" in names and "map.png" not in names
    assert is_png(tmp_path / "figs" / "scan.png")


def test_verdict_legend_lists_every_verdict_present_with_its_count():
    from vibsand.viz.plot import _verdict_handles

    labels = ["invalid", "flat", "oscillon", "several", "extended"]
    handles = _verdict_handles(labels, [1, 1, 1, 4, 2])     # oscillon is a minority at its point
    assert [h.get_label() for h in handles] == ["flat (3)", "oscillon (1)", "extended (1)"]


def test_nearly_flat_profiles_are_drawn_as_deviation_from_their_level_with_the_scale_named():
    import numpy as np

    from vibsand.viz.plot import _profile_scale

    x = np.linspace(0, 1, 50)
    h = 0.97 + 3e-4 * np.sin(2 * np.pi * x)
    off, fac, label = _profile_scale([h])
    shown = (h - off) * fac
    assert off == pytest.approx(0.97, abs=1e-6) and "1e-4" in label
    # spread 6e-4 -> scale 1e-4: the axis shows the deviation as +-3 (in 1e-4 h0), centred on 0
    assert fac == 1e4 and np.ptp(shown) == pytest.approx(6.0, rel=1e-3)
    assert np.abs(shown).max() == pytest.approx(3.0, rel=1e-3) and abs(shown.mean()) < 1e-9
    off, fac, label = _profile_scale([1 + 0.5 * np.sin(2 * np.pi * x)])
    assert (off, fac, label) == (0.0, 1.0, "h / h0")
