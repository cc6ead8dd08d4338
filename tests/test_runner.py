"""The run driver: batches, groups, threads, resume bit for bit, kill-and-resume, verdicts and ramps."""
import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from support import HD_BASE, HYSTERESIS, RADIAL, assert_same, scene, scene_and_reference, text

from vibsand.scan.runner import plan_batches, run_group, run_scene
from vibsand.scan.scene import parse_scene, scene_text
from vibsand.scan.verdict import EXTENDED, FLAT, INVALID, Thresholds, classify

# the last row's time step collapses at once: frozen, invalid
SCAN_D = scene(HD_BASE, name="scan", periods=30, seeds={"repeats": 2}, verdict__last=10, record__snapshot_every=3,
               parameters__table={"v0": [0.5, 1.5, 1.5], "B0": [0.1, 0.1, 1e14]}, parameters__grid={"cells": [32, 40]},
               numerics={"batch_size": 3, "periods_per_launch": 10, "threads": 1})
SCAN = scene_text(SCAN_D)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    s = run_scene(parse_scene(SCAN), out, progress=False)
    assert s.complete and s.n_run == 12
    return out


def test_a_run_s_time_split_adds_up_to_its_wall_time_and_is_printed(tmp_path):
    """kernel, host and HDF5 seconds: each positive, summing to the run's wall time; one line in the summary."""
    s = run_scene(parse_scene(SCAN), tmp_path / "t.h5", progress=False)
    sp = s.split
    assert set(sp) == {"kernel", "host", "HDF5"} and all(v > 0 for v in sp.values()), sp
    assert sum(sp.values()) == pytest.approx(s.seconds, rel=1e-9)
    assert sp["kernel"] < s.seconds and sp["HDF5"] < s.seconds
    assert any(line.startswith("time: kernel ") and " HDF5 " in line for line in s.lines())
    # a run with nothing left to do has no split to give
    assert run_scene(parse_scene(SCAN), tmp_path / "t.h5", progress=False).split is None


def test_plan_batches_are_aligned_blocks():
    b = plan_batches(np.array([0, 1, 2, 5, 6, 7, 8, 9]), 4)
    assert [list(x) for x in b] == [[0, 1, 2], [5, 6, 7], [8, 9]]


def test_reference_run_has_every_member_done_with_a_verdict(reference):
    with h5py.File(reference, "r") as f:
        assert f.attrs["complete"] == 1
        assert f["members/done"][...].all()
        v = f["members/verdict"][...]
        assert (v >= 0).all()
        v0 = f["members/params/v0"][...]
        bad = f["members/params/B0"][...] > 1
        assert set(v[v0 == 0.5]) == {FLAT}
        assert set(v[(v0 == 1.5) & ~bad]) == {EXTENDED}      # an extended period-2 pattern
        assert set(v[bad]) == {INVALID}
        st = f["members/status"][...]
        assert (st[bad] == 3).all() and (st[~bad] == 0).all()
        # frozen members have NaN observables after they froze, the others none
        obs = f["obs"][...]
        assert np.isfinite(obs[~bad]).all()
        assert np.isnan(obs[bad][:, -1]).all()
        # snapshots: 10 per member, NaN-padded beyond each member's cells
        cells = f["members/cells"][...]
        sh = f["snapshots/h"][...]
        assert sh.shape == (12, 10, 40)
        assert np.isnan(sh[cells == 32][:, :, 32:]).all()
        assert np.isfinite(sh[(cells == 40) & ~bad]).all()
        assert np.isnan(sh[bad]).all()
        np.testing.assert_array_equal(f["snapshots/periods"][...], np.arange(2, 30, 3))
        # provenance
        for k in ("vibsand_version", "warp_version", "device", "scene_text", "created_utc", "finished_utc"):
            assert f.attrs[k] != ""
        assert f.attrs["scene_text"] == SCAN


def test_stored_verdicts_are_the_classifier_of_the_stored_observables(reference):
    with h5py.File(reference, "r") as f:
        obs = f["obs"][:, -10:, :]
        code, _ = classify(obs, f["members/status"][...], f["members/params/length"][...],
                           Thresholds(last=10))
        np.testing.assert_array_equal(code, f["members/verdict"][...])


def test_a_member_of_a_batch_equals_the_member_run_alone(reference):
    sc = parse_scene(SCAN)
    keys = sc.members.group_keys()
    i = 7
    alone = run_group(sc, keys[i], np.array([i]), "cpu")
    with h5py.File(reference, "r") as f:
        n = int(f["members/cells"][i])
        np.testing.assert_array_equal(alone.obs[0], f["obs"][i])
        np.testing.assert_array_equal(alone.final_h[0], f["final/h"][i, :n])


def test_resume_after_an_interruption_equals_the_uninterrupted_run(reference, tmp_path):
    out = tmp_path / "resumed.h5"
    sc = parse_scene(SCAN)
    s1 = run_scene(sc, out, progress=False, max_batches=2)
    assert not s1.complete and s1.n_run == 6
    with h5py.File(out, "r") as f:
        assert f["members/done"][...].sum() == 6 and f.attrs["complete"] == 0
    # resume with another batch size and threads: composition must not matter
    s2 = run_scene(sc, out, progress=False, batch_size=5, threads=2)
    assert s2.complete and s2.resumed and s2.n_done_before == 6 and s2.n_run == 6
    assert_same(reference, out)


def test_threads_do_not_change_results(reference, tmp_path):
    out = tmp_path / "threads.h5"
    run_scene(parse_scene(SCAN), out, progress=False, threads=2, batch_size=12)
    assert_same(reference, out)


def test_the_tiled_cpu_kernel_gives_one_result_whatever_the_threads_and_batches(tmp_path):
    """numerics.kernel = "tiled" on the CPU: concurrent launches run copies of the kernel (Warp's
    CPU tile arena is per module), and the results do not depend on threads or batch size."""
    sc = parse_scene(scene_text(scene(SCAN_D, numerics__kernel="tiled")))
    assert sc.numerics.kernel == "tiled"
    one = tmp_path / "one.h5"
    run_scene(sc, one, progress=False, threads=1)
    two = tmp_path / "two.h5"
    run_scene(sc, two, progress=False, threads=2, batch_size=12)
    assert_same(one, two)
    with h5py.File(one, "r") as f:
        assert f["members/done"][...].all()


def test_a_member_s_kernel_does_not_depend_on_the_p_of_its_batch_companions(tmp_path):
    """Members with p1 = p2 = 1 run a kernel built without pow(), which on the CPU's vectorised
    tiled kernel differs from the general build in the last bits (N = 32, float32: 6e-8 in h);
    the runner groups members by it, so batch size 1 and 4 give the same file bit for bit."""
    text = """
name = "pmix"
periods = 3
[model]
cells = 32
effects = "all"
[parameters]
length = 20.0
gamma = 2.5
[parameters.table]
p1 = [1.0, 1.5, 1.0, 1.5]
[initial]
kind = "oscillon"
ic_amp = 1.0
noise = 0.01
[numerics]
batch_size = BS
periods_per_launch = 3
threads = 1
"""
    files = []
    for bs in (1, 4):
        files.append(tmp_path / f"b{bs}.h5")
        run_scene(parse_scene(text.replace("BS", str(bs))), files[-1], progress=False)
    assert_same(*files)


def test_rerunning_a_finished_file_changes_nothing(reference, tmp_path):
    import shutil

    out = tmp_path / "again.h5"
    shutil.copy(reference, out)
    s = run_scene(parse_scene(SCAN), out, progress=False)
    assert s.n_run == 0 and s.complete
    assert_same(reference, out)


def test_kill_with_sigkill_mid_run_then_resume_equals_uninterrupted(tmp_path):
    # a slower scene so the kill lands mid-run; a member per batch, flushed after each
    text = scene_text(scene(SCAN_D, periods=600, numerics__batch_size=1))
    sf, ref = scene_and_reference(tmp_path, text, "slow")
    out = tmp_path / "killed.h5"
    env = dict(os.environ, HDF5_USE_FILE_LOCKING="FALSE")
    cmd = [sys.executable, "-m", "vibsand", "run", str(sf), "-o", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    done = 0
    t0 = time.time()
    try:
        while time.time() - t0 < 60 and proc.poll() is None:
            time.sleep(0.05)
            if out.exists():
                try:
                    with h5py.File(out, "r", locking=False) as f:
                        done = int(f["members/done"][...].sum())
                except Exception:
                    continue
                if done >= 3:
                    break
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert out.exists()
    with h5py.File(out, "r") as f:  # the killed file still opens
        n_done = int(f["members/done"][...].sum())
        assert f.attrs["format"] == "vibsand-scan"
    assert n_done < 12, "the run finished before the kill; make the scene slower"
    s = run_scene(parse_scene(text, name="slow"), out, progress=False)
    assert s.complete and s.n_done_before == n_done
    assert_same(ref, out)


RAMP = text(HYSTERESIS, name="tiny-hysteresis", model__cells=48, numerics__periods_per_launch=15, verdict={"last": 20},
            ramp={"gamma_min": 2.2, "gamma_max": 3.2, "step": 0.1, "dwell": 30})


def test_tiny_hysteresis_ramp_has_onset_above_decay(tmp_path):
    out = tmp_path / "ramp.h5"
    s = run_scene(parse_scene(RAMP), out, progress=False)
    assert s.complete
    with h5py.File(out, "r") as f:
        onset, decay = f["ramp/onset"][0], f["ramp/decay"][0]
        g = f["ramp/gamma"][...]
        amp = f["ramp/amp"][0]
        assert np.isfinite(onset) and np.isfinite(decay)
        assert onset > decay + 0.2, (onset, decay)
        # the loop: at the same Gamma the amplitude is larger on the way down
        up = {round(x, 6): a for x, a, d in zip(g, amp, f["ramp/direction"][...]) if d > 0}
        dn = {round(x, 6): a for x, a, d in zip(g, amp, f["ramp/direction"][...]) if d < 0}
        mid = round(float(decay) + 0.1, 6)
        assert dn[mid] > 10 * up[mid]
        assert f["ramp/stats/onset_mean"][0] == onset and f["ramp/stats/n"][0] == 1


# --------------------------------------------------------------------------- kind = "state"
def state_run(file: str, **over) -> str:
    """Two grids and two noise levels started from member 0 of the state `file`."""
    return text(name="from-state", periods=6, model={"geometry": "radial", "cells": 128}, record=None,
                parameters={**RADIAL, "length": 20.0, "grid": {"cells": [96, 128], "noise": [0.0, 0.01]}},
                initial={"kind": "state", "file": file, "member": 0}, numerics={"periods_per_launch": 4, "threads": 1},
                verdict__last=4, **over)


def test_a_state_seeded_scene_equals_an_ensemble_run_from_the_given_state_bit_for_bit(tmp_path):
    from vibsand.io.states import load_state, remap
    from vibsand.sim.params import SPECS, ParamTable
    from vibsand.sim.solver import Effects, Ensemble

    out = tmp_path / "s.h5"
    sc = parse_scene(state_run("radial-oscillon"))
    run_scene(sc, out, progress=False)
    st = load_state("radial-oscillon")
    with h5py.File(out, "r") as f:
        for i in range(sc.size):
            n = int(sc.members.structural["cells"][i])
            h0, v0 = remap(st.h, st.v, length=20.0, geometry="radial", cells=n)
            ens = Ensemble(ParamTable({k: sc.members.params[k][i:i + 1] for k in SPECS}),
                           effects=Effects.oscillon(geometry="radial", boundary="wall"), n_cells=n,
                           seeds=sc.members.seeds[i:i + 1], ic="given", initial=(h0[None], v0[None]))
            obs = np.concatenate([ens.advance(k).obs for k in (4, 2)], axis=1)
            h, v = ens.state()
            assert f["obs"][i].tobytes() == obs[0].tobytes()
            assert f["final/h"][i, :n].tobytes() == h[0].tobytes()
            assert f["final/v"][i, :n].tobytes() == v[0].tobytes()
            assert f["members/ic_kind"][i] == b"state"
        s = json.loads(f.attrs["sessions"])[0]["initial_state"]
        assert s == {"source": "builtin:radial-oscillon", "member": 0, "digest": st.digest}


def test_resuming_with_a_changed_state_file_is_refused_and_the_same_one_resumes_bit_for_bit(tmp_path):
    import shutil

    from vibsand.errors import InputError
    from vibsand.io.states import builtin_state_path

    src = tmp_path / "osc.h5"
    shutil.copy(builtin_state_path("radial-oscillon"), src)
    text = state_run(str(src), numerics__batch_size=1)
    ref, out = tmp_path / "ref.h5", tmp_path / "out.h5"
    run_scene(parse_scene(text), ref, progress=False)
    run_scene(parse_scene(text), out, progress=False, max_batches=2)
    with h5py.File(src, "r+") as f:  # the state behind initial.file changes between the runs
        h00 = f["final/h"][0, 0]
        f["final/h"][0, 0] = h00 + 1e-3
    with pytest.raises(InputError) as e:
        run_scene(parse_scene(text), out, progress=False)
    assert e.value.field == "initial.file"
    with h5py.File(src, "r+") as f:
        f["final/h"][0, 0] = h00
    s = run_scene(parse_scene(text), out, progress=False)
    assert s.complete and s.n_done_before == 2
    assert_same(ref, out)


def test_select_nearest_starts_each_member_from_the_stored_state_nearest_its_parameters(tmp_path):
    """[initial] select = "nearest" over a file of three states at Gamma 2.9, 3.0, 3.1: members at
    Gamma 2.92, 3.04 and 3.3 start from the first, second and third (remapped to their grid), the
    scene runs, and its session names the file and "nearest"."""
    from vibsand.io.orbit_io import write_states
    from vibsand.orbit.shoot import Orbit
    from vibsand.scan.runner import state_initial
    from vibsand.sim.params import RADIAL_OSCILLON
    from vibsand.sim.solver import Effects

    eff = Effects.oscillon(geometry="radial", boundary="wall")
    orbs = [Orbit({**RADIAL_OSCILLON, "gamma": g, "length": 20.0}, eff, 32) for g in (2.9, 3.0, 3.1)]
    r = (np.arange(32) + 0.5) * 20.0 / 32
    U = np.array([o.pack(1 + a * np.exp(-r ** 2 / 8), np.zeros(32)) for o, a in zip(orbs, (0.1, 0.2, 0.3))])
    src = tmp_path / "three.h5"
    write_states(src, fmt="vibsand-branch", orbits=orbs, U=U, t=0.0, verdicts=["oscillon"] * 3,
                 extra=lambda f: f.create_dataset("stable", data=np.ones(3, dtype=np.uint8)))
    txt = text(name="nearest", periods=4, model={"geometry": "radial", "cells": 32}, record=None,
               parameters={**{k: v for k, v in RADIAL.items() if k != "gamma"}, "length": 20.0,
                           "grid": {"gamma": [2.92, 3.04, 3.3]}},
               initial={"kind": "state", "file": str(src), "select": "nearest"},
               numerics={"periods_per_launch": 4, "threads": 1}, verdict__last=4)
    sc = parse_scene(txt)
    h, v = state_initial(sc, np.arange(3), 32, "wall")
    order = np.argsort(sc.members.params["gamma"])
    for row, want in zip(order, (0, 1, 2)):
        assert np.array_equal(h[row], U[want, :32]), (row, want)
    out = tmp_path / "out.h5"
    assert run_scene(sc, out, progress=False).complete
    with h5py.File(out, "r") as f:
        s = json.loads(f.attrs["sessions"])[0]["initial_state"]
    assert s["member"] == "nearest" and s["source"] == str(src)


def test_select_nearest_over_a_file_of_one_state_starts_every_member_from_it(tmp_path):
    """A states file of one state (scripts/inside_seeds.py can write one) has no parameter axis to measure
    nearness in: every member starts from that state (it raised StopIteration inside the runner)."""
    from vibsand.io.orbit_io import write_states
    from vibsand.orbit.shoot import Orbit
    from vibsand.scan.runner import state_initial
    from vibsand.sim.params import RADIAL_OSCILLON
    from vibsand.sim.solver import Effects

    eff = Effects.oscillon(geometry="radial", boundary="wall")
    orb = Orbit({**RADIAL_OSCILLON, "gamma": 3.0, "length": 20.0}, eff, 32)
    r = (np.arange(32) + 0.5) * 20.0 / 32
    U = orb.pack(1 + 0.2 * np.exp(-r ** 2 / 8), np.zeros(32))[None]
    src = tmp_path / "one.h5"
    write_states(src, fmt="vibsand-states", orbits=[orb], U=U, t=0.0, verdicts=["not run"])
    txt = text(name="one", periods=4, model={"geometry": "radial", "cells": 32}, record=None,
               parameters={**{k: v for k, v in RADIAL.items() if k != "gamma"}, "length": 20.0,
                           "grid": {"gamma": [2.92, 3.04]}},
               initial={"kind": "state", "file": str(src), "select": "nearest"},
               numerics={"periods_per_launch": 4, "threads": 1}, verdict__last=4)
    sc = parse_scene(txt)
    h, _ = state_initial(sc, np.arange(2), 32, "wall")
    assert all(np.array_equal(row, U[0, :32]) for row in h)
    assert run_scene(sc, tmp_path / "out.h5", progress=False).complete


def test_a_state_stored_at_mid_flight_is_carried_to_the_scene_s_phase_under_each_member_s_parameters(tmp_path):
    """The built-in radial oscillon (a periodic state at phase 0) carried to mid-flight and stored there: its
    StoredState.phase is 0.5, and a phase-0 scene starts each member from it advanced the other half period under
    that member's own Gamma (vibsand.scan.runner.carry_to_phase): at the state's own Gamma that is the orbit one
    period on (it is period 2: the other half of the oscillon's cycle), at another Gamma what Orbit.shift gives there, while the stored
    mid-flight state itself is far from both; the run completes."""
    from vibsand.io.orbit_io import write_states
    from vibsand.io.states import load_state
    from vibsand.orbit.shoot import Orbit
    from vibsand.scan.runner import state_initial

    st = load_state("radial-oscillon")
    assert st.phase == 0.0
    orb = Orbit(st.params, st.effects, st.cells, periods=2, drive=st.drive)
    um, om = orb.shift(orb.pack(st.h, st.v)[None], 0.5)
    src = tmp_path / "mid.h5"
    write_states(src, fmt="vibsand-states", orbits=[om], U=um, t=1.5 * 2 * np.pi / st.params["omega"],
                 verdicts=["not run"])
    mid = load_state(str(src))
    assert mid.phase == 0.5
    gammas = [st.params["gamma"], 3.2]
    txt = text(name="mid", periods=4, model={"geometry": "radial", "boundary": "wall", "cells": st.cells,
                                             "effects": "all", "drive": "ball"},
               record=None, parameters={**{k: v for k, v in RADIAL.items() if k != "gamma"}, "length": 20.0,
                                        "grid": {"gamma": gammas}},
               initial={"kind": "state", "file": str(src), "member": 0, "noise": 0.0},
               numerics={"periods_per_launch": 4, "threads": 1, "precision": "float64"}, verdict__last=4)
    sc = parse_scene(txt)
    h, v = state_initial(sc, np.arange(2), st.cells, "wall", effects=st.effects, drive="ball")
    g = sc.members.params["gamma"]
    own = int(np.argmin(np.abs(g - st.params["gamma"])))
    p1, _, _ = orb.flow(orb.pack(st.h, st.v)[None], periods=1)    # a period-2 orbit: half of it on
    h1, v1 = orb.unpack(p1)
    np.testing.assert_allclose(h[own], h1[0], rtol=0, atol=1e-7)    # measured 6.4e-9 (the window cut at 0.5)
    np.testing.assert_allclose(v[own], v1[0], rtol=0, atol=1e-7)
    assert np.abs(mid.h - h1[0]).max() > 1e-2          # without the carry the member would start far off
    other = 1 - own
    there, _ = om.with_param("gamma", float(g[other])).shift(um, 0.0)
    hs, vs = orb.unpack(there)
    np.testing.assert_allclose(h[other], hs[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(v[other], vs[0], rtol=0, atol=1e-12)
    assert run_scene(sc, tmp_path / "out.h5", progress=False).complete
