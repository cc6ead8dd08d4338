"""vibsand.sim.machine: the one description of a machine that every benchmark's JSON carries."""
import json
import os

from vibsand.sim import machine

KEYS = {"host", "platform", "python", "cpu_model", "cpu_count", "device", "device_name", "time", "argv", "versions"}


def test_describe_has_every_documented_key_and_is_json():
    d = machine.describe("cpu", argv=["--x", "1"])
    assert set(d) == KEYS
    assert d["argv"] == ["--x", "1"] and d["device"] == "cpu"
    assert json.loads(json.dumps(d)) == d


def test_cpu_count_is_the_affinity_mask_not_the_machine_total():
    assert machine.cpu_count() == len(os.sched_getaffinity(0))


def test_device_name_on_the_cpu_is_the_cpu_model_and_needs_no_warp():
    assert machine.device_name("cpu") == machine.cpu_model() == machine.device_name(None)
    assert machine.cpu_model().strip() != ""


def test_versions_lists_installed_packages_and_leaves_absent_ones_out():
    v = machine.versions(("numpy", "warp-lang", "no-such-package-vibsand"))
    import numpy as np

    assert v["numpy"] == np.__version__ and "warp-lang" in v
    assert "no-such-package-vibsand" not in v


def test_device_name_of_a_device_warp_lacks_is_none_not_an_error():
    assert machine.device_name("cuda:63") is None


def test_write_result_sets_the_wall_time_and_writes_the_document(tmp_path):
    import time

    t0 = time.perf_counter()
    doc = {"machine": machine.describe("cpu", argv=[]), "rows": [1, 2]}
    machine.write_result(tmp_path / "r.json", doc, t0)
    text = (tmp_path / "r.json").read_text()
    assert json.loads(text) == doc and 0 <= doc["wall_s"] <= time.perf_counter() - t0
    assert text == json.dumps(doc, indent=1)      # what the scripts wrote by hand before
