"""Adaptive refinement ([refine]): new members only where neighbouring verdicts differ, the
boundary estimate converges to the tolerance, the file grows resumably, and on a real
simulated onset the boundary sits where linear theory puts it."""
import copy

import h5py
import numpy as np
import pytest

from vibsand.errors import InputError
from vibsand.scan.refine import Lattice, RefineSpec, crossings, mixed_leaves, point_labels, replay
from vibsand.scan.runner import run_scene
from vibsand.scan.scene import parse_scene, scene_from_dict
from vibsand.scan.space import Space

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib


# --------------------------------------------------------------------------- the algorithm alone
def curve(om):
    """A curved synthetic boundary Gamma_b(omega) (no simulation involved)."""
    return 2.0 + 0.3 * (om - 1.0) ** 2 + 0.1 * np.sin(3.0 * om)


def synthetic(tol=(0.01, 0.02), rounds=12):
    g = tuple(np.linspace(1.9, 3.1, 7))
    o = tuple(np.linspace(1.0, 2.5, 7))
    space = Space(grid=(("gamma", g), ("omega", o)))
    spec = RefineSpec(parameters=("gamma", "omega"), tolerance=tol, rounds=rounds, region=None, max_members=10**6)
    lat = Lattice(spec, space)

    def label(K):
        return (lat.value(0, K[:, 0]) > curve(lat.value(1, K[:, 1]))).astype(int)

    ctx, K = lat.base_coords(np.arange(space.n_points))
    rnd = np.zeros(ctx.size, dtype=int)
    lab = label(K)
    history = []
    for r in range(1, rounds + 1):
        nc, nk, leaves = replay(lat, ctx, K, rnd, lab, r)
        history.append((r, nk.copy(), leaves))
        if nk.shape[0]:
            ctx, K = np.r_[ctx, nc], np.r_[K, nk]
            rnd, lab = np.r_[rnd, np.full(nc.size, r)], np.r_[lab, label(nk)]
        left = mixed_leaves(lat, leaves, ctx, K, lab)
        if nk.shape[0] == 0 and not any(lv < lat.R for lv in left):
            break
    return lat, ctx, K, rnd, lab, history


def test_new_members_lie_only_in_cells_that_straddle_the_boundary():
    lat, ctx, K, rnd, lab, history = synthetic()
    om_dense = np.linspace(1.0, 2.5, 20001)
    g_dense = curve(om_dense)
    for r in range(1, int(rnd.max()) + 1):
        new = K[rnd == r]
        assert new.shape[0] > 0
        g, om = lat.value(0, new[:, 0]), lat.value(1, new[:, 1])
        # the parent cell of a round-r point has edges of the level-(r-1) step: the boundary
        # passes within one such edge (in both axes) of every new point
        eg = lat.spacing(0, r - 1)
        eo = lat.spacing(1, r - 1)
        for gi, oi in zip(g, om):
            near = np.abs(om_dense - oi) <= eo + 1e-12
            assert np.min(np.abs(g_dense[near] - gi)) <= eg + 1e-12, (r, gi, oi)
    # and far fewer than a uniform grid of the same resolution
    assert K.shape[0] < lat.uniform_points() / 10


def test_the_boundary_estimate_converges_to_the_tolerance():
    tol = (0.01, 0.02)
    lat, ctx, K, rnd, lab, history = synthetic(tol=tol)
    errs, gaps = [], []
    for r in range(0, int(rnd.max()) + 1):
        sel = rnd <= r
        cr = crossings(lat, ctx[sel], K[sel], lab[sel], axis=0)
        om = lat.value(1, cr["coords"][:, 1])
        err = np.abs(cr["value"] - curve(om))
        assert (err <= cr["half_gap"] + 1e-12).all()   # every estimate brackets the truth
        errs.append(err.max())
        gaps.append(cr["half_gap"].max())
    # the bracket halves every round until the finest level, and ends inside the tolerance
    for a, b in zip(gaps[:lat.levels[0]], gaps[1:lat.levels[0] + 1]):
        assert b <= 0.5 * a + 1e-12
    assert gaps[-1] <= tol[0] / 2 and errs[-1] <= tol[0] / 2
    # every crossing line at the finest omega spacing is present along the whole curve
    cr = crossings(lat, ctx, K, lab, axis=0)
    oms = np.unique(lat.value(1, cr["coords"][:, 1]))
    assert np.max(np.diff(oms)) <= tol[1] + 1e-12


def test_refinement_stops_when_resolved_and_uses_at_most_the_tolerances_levels():
    lat, ctx, K, rnd, lab, history = synthetic(tol=(0.05, 0.1))
    assert lat.levels == (2, 2)
    assert lat.spacing(0, 2) <= 0.05 * (1 + 1e-9) and lat.spacing(1, 2) <= 0.1 * (1 + 1e-9)
    assert history[-1][1].shape[0] == 0   # the last round found nothing new to add


def test_point_labels_majority_and_region():
    verdict = np.array([1, 4, 4, 2, 2, 1, 0, 0, 0])
    point = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])
    pts, lab = point_labels(verdict, point)
    assert list(pts) == [0, 1, 2] and list(lab) == [4, 2, 0]
    _, lab = point_labels(verdict, point, region=("oscillon", "several"))
    assert list(lab) == [0, 1, 0]


# --------------------------------------------------------------------------- scene validation
SCENE = """
name = "refine"
periods = 40
[model]
cells = 32
effects = ["saturation", "advection"]
drive = "delta"
[parameters]
D1 = 0.37
D2 = 0.37
B0 = 0.45
length = 20.0
[parameters.grid]
v0 = { start = 2.0, stop = 5.0, num = 4 }
omega = { start = 1.2, stop = 2.0, num = 3 }
[initial]
noise = 0.01
[numerics]
periods_per_launch = 20
batch_size = 8
threads = 1
[verdict]
last = 10
[refine]
tolerance = { v0 = 0.1, omega = 0.1 }
rounds = 8
"""


def scene_dict():
    return tomllib.loads(SCENE)


def test_refine_scene_parses_with_defaults():
    sc = parse_scene(SCENE)
    assert sc.refine.parameters == ("v0", "omega") and sc.refine.tolerance == (0.1, 0.1)
    assert sc.refine.region is None and sc.size == 12
    d = scene_dict()
    d["refine"] = {"tolerance": 0.05, "parameters": ["omega"], "region": ["extended"]}
    sc = scene_from_dict(d)
    assert sc.refine.parameters == ("omega",) and sc.refine.tolerance == (0.05,)
    assert sc.refine.region == ("extended",)


@pytest.mark.parametrize("patch,field", [
    ({"tolerance": None}, "refine.tolerance"),
    ({"tolerance": 0.0}, "refine.tolerance"),
    ({"tolerance": {"v0": 0.1}}, "refine.tolerance.omega"),
    ({"parameters": ["gamma"]}, "refine.parameters[0]"),
    ({"parameters": []}, "refine.parameters"),
    ({"parameters": ["v0", "v0"]}, "refine.parameters[1]"),
    ({"rounds": 0}, "refine.rounds"),
    ({"region": ["blob"]}, "refine.region[0]"),
    ({"region": "some"}, "refine.region"),
    ({"steps": 3}, "refine.steps"),
])
def test_bad_refine_tables_name_the_field(patch, field):
    d = scene_dict()
    for k, v in patch.items():
        if v is None:
            del d["refine"][k]
        else:
            d["refine"][k] = v
    with pytest.raises(InputError) as e:
        scene_from_dict(d)
    assert e.value.field == field


def test_refine_needs_a_grid_and_no_ramp():
    d = scene_dict()
    d["parameters"]["v0"] = 3.0
    del d["parameters"]["grid"]
    with pytest.raises(InputError) as e:
        scene_from_dict(d)
    assert e.value.field == "refine"
    d = scene_dict()
    d["model"].update(drive="ball")
    del d["parameters"]["grid"]["v0"]
    del d["periods"]
    d["refine"]["tolerance"] = 0.1
    d["ramp"] = {"gamma_min": 2.0, "gamma_max": 3.0, "step": 0.5, "dwell": 4}
    with pytest.raises(InputError) as e:
        scene_from_dict(d)
    assert e.value.field == "refine"


# --------------------------------------------------------------------------- runs into one file
@pytest.fixture(scope="module")
def refined(tmp_path_factory):
    out = tmp_path_factory.mktemp("refine") / "ref.h5"
    s = run_scene(parse_scene(SCENE), out, progress=False)
    assert s.complete
    return out, s


def test_refined_members_land_in_the_same_file(refined):
    import json

    out, s = refined
    with h5py.File(out, "r") as f:
        m = int(f.attrs["n_members"])
        assert m == s.n_members > 12 and f.attrs["complete"] == 1
        rnd = f["members/round"][...]
        assert rnd.shape == (m,) and (rnd[:12] == 0).all() and rnd.max() >= 3
        assert (np.diff(rnd) >= 0).all()
        assert f["obs"].shape[0] == m and f["members/done"][...].all()
        assert (f["members/verdict"][...] >= 0).all()
        assert list(f["members/point"][...]) == list(range(m))
        ref = json.loads(f.attrs["refine"])
        assert ref["resolved"] and ref["members"] == m and sum(ref["members_per_round"]) == m
        assert ref["uniform_members"] == 49 * 9  # (3 * 16 + 1) x (2 * 4 + 1)
        assert m < ref["uniform_members"] / 3
    assert any("uniform grid" in line for line in s.lines())


def test_the_refined_boundary_sits_at_the_linear_onset(refined):
    """Delta drive, no fluidization: a layer below the linear threshold v0_c(omega) of its
    periodic domain's modes stays flat, one well above it makes waves."""
    from vibsand.theory.linear import neutral_v0

    out, _ = refined
    with h5py.File(out, "r") as f:
        v0 = f["members/params/v0"][...]
        om = f["members/params/omega"][...]
        v = f["members/verdict"][...]
    q = 2 * np.pi * np.arange(1, 32) / 20.0
    vc = np.array([neutral_v0(q, 0.45, 0.37, 0.37, 2 * np.pi / w).min() for w in om])
    ratio = v0 / vc
    assert set(v[ratio < 1.0]) == {1}            # flat
    assert set(v[ratio > 1.15]) == {4}           # extended
    # the refinement spent its members at the threshold
    assert np.mean(np.abs(ratio[12:] - 1.08) < 0.15) > 0.6


def test_refined_run_resumes_bit_for_bit(refined, tmp_path):
    from test_runner import assert_same

    ref, _ = refined
    out = tmp_path / "part.h5"
    sc = parse_scene(SCENE)
    n = 0
    s = run_scene(sc, out, progress=False, max_batches=2)
    while not s.complete:
        s = run_scene(sc, out, progress=False, max_batches=2, batch_size=5)
        n += 1
        assert n < 40
    assert n >= 3
    assert_same(ref, out)


def test_a_crash_inside_an_append_is_rolled_back(refined, tmp_path, monkeypatch):
    from test_runner import assert_same

    from vibsand.io import store as store_mod
    from vibsand.io.store import StoreError

    ref, _ = refined
    out = tmp_path / "crash.h5"
    orig = store_mod.Store.set_refine

    def dies(self, round_, js, n_members=None):
        if n_members is not None and round_ == 2:
            raise StoreError("killed before the commit (simulated)")
        return orig(self, round_, js, n_members)

    monkeypatch.setattr(store_mod.Store, "set_refine", dies)
    with pytest.raises(StoreError):
        run_scene(parse_scene(SCENE), out, progress=False)
    with h5py.File(out, "r") as f:   # the rows were resized in, but n_members was not committed
        assert f["obs"].shape[0] > f.attrs["n_members"]
    monkeypatch.setattr(store_mod.Store, "set_refine", orig)
    s = run_scene(parse_scene(SCENE), out, progress=False)
    assert s.complete and s.resumed
    assert_same(ref, out)


def test_refined_map_plot(refined, tmp_path):
    from vibsand.viz.plot import plot_file

    out, _ = refined
    paths = plot_file(out, tmp_path / "figs")
    p = [x for x in paths if x.name == "map.png"]
    assert p and p[0].stat().st_size > 2000


def test_seed_modes_and_repeats_in_new_rounds(tmp_path):
    d = scene_dict()
    d["seeds"] = {"repeats": 2, "mode": "repeat", "base": 5}
    d["refine"] = {"tolerance": {"v0": 0.5, "omega": 0.4}, "rounds": 2}
    text = tomllib_dumps(d)
    out = tmp_path / "rep.h5"
    s = run_scene(parse_scene(text), out, progress=False)
    assert s.complete
    with h5py.File(out, "r") as f:
        seed, rep, point = f["members/seed"][...], f["members/repeat"][...], f["members/point"][...]
        assert set(seed) == {5, 6} and (seed == 5 + rep).all()
        assert (np.bincount(point) == 2).all()


def tomllib_dumps(d) -> str:
    """A tiny TOML writer for the nested tables of these tests."""
    def val(x):
        if isinstance(x, bool):
            return "true" if x else "false"
        if isinstance(x, str):
            return '"' + x + '"'
        if isinstance(x, list):
            return "[" + ", ".join(val(y) for y in x) + "]"
        if isinstance(x, dict):
            return "{ " + ", ".join(f"{k} = {val(v)}" for k, v in x.items()) + " }"
        return repr(x)

    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {val(v)}")

    def emit(prefix, t):
        sub = []
        lines.append(f"[{prefix}]")
        for k, v in t.items():
            if isinstance(v, dict) and (prefix == "parameters" and k in ("grid", "table", "random")):
                sub.append((f"{prefix}.{k}", v))
            else:
                lines.append(f"{k} = {val(v)}")
        for p, s in sub:
            emit(p, s)

    for k, v in tables:
        emit(k, copy.deepcopy(v))
    return "\n".join(lines) + "\n"


def test_a_refined_file_that_no_longer_opens_is_rebuilt_from_its_journal(refined, tmp_path):
    """A refined run stopped in a later round, its file then truncated (as HDF5 leaves a file that died
    inside a flush): the resume rebuilds round 0, replans the rounds from the journal's verdicts, takes
    every journalled member from the journal, and equals the uninterrupted run bit for bit."""
    from test_runner import assert_same

    ref, _ = refined
    out = tmp_path / "part.h5"
    sc = parse_scene(SCENE)
    s = run_scene(sc, out, progress=False, max_batches=4)
    with h5py.File(out, "r") as f:
        assert int(f["members/round"][...].max()) >= 1    # the run reached a refinement round
    data = out.read_bytes()
    out.write_bytes(data[: len(data) // 2])
    s = run_scene(sc, out, progress=False)
    assert s.complete and any(n.startswith(f"rebuilt {out} from its journal") for n in s.notes), s.notes
    assert_same(ref, out)
