"""The surface-of-revolution rendering of radial layers writes a picture of the profile."""
import numpy as np

from vibsand.viz.radial import radial_pair, surface_of_revolution


def test_surface_of_revolution_writes_a_png(tmp_path):
    r = (np.arange(64) + 0.5) * 0.25
    h = 1.0 + 0.8 * np.exp(-(r / 1.5) ** 2) - 0.2 * np.exp(-((r - 4.0) / 1.0) ** 2)
    p = surface_of_revolution(r, h, tmp_path / "s.png", title="peak with a rim")
    assert (tmp_path / "s.png").stat().st_size > 5000
    p2 = radial_pair(r, h, 2.0 - h, tmp_path / "pair.png")
    assert (tmp_path / "pair.png").stat().st_size > 5000
    assert str(p).endswith("s.png") and str(p2).endswith("pair.png")


def test_vibsand_plot_draws_the_surface_for_a_radial_member(tmp_path):
    from vibsand.cli.main import main

    scene = tmp_path / "rad.toml"
    scene.write_text("""name = "radial-smoke"
periods = 2
[model]
geometry = "radial"
boundary = "wall"
cells = 32
effects = "all"
[parameters]
gamma = 2.5
length = 10.0
[initial]
kind = "oscillon"
ic_amp = 1.0
[record]
snapshots = true
snapshot_every = 1
""")
    out = tmp_path / "rad.h5"
    assert main([ "run", str(scene), "-o", str(out)]) == 0
    assert main(["plot", str(out), "-o", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "surface.png").stat().st_size > 5000
