"""Each method computes today what it computed when its fixture was recorded: the same
events (wall times aside) and the same bytes in every tensor of its last checkpoint and
policy file. See tests/behaviour.py for what a fixture holds and how to record one."""

import copy
import json

import pytest

from tests.behaviour import CONFIGS, differences, fixture_path, machine_key, run_method


@pytest.mark.parametrize("method", list(CONFIGS))
def test_same_events_and_weights_as_recorded(method, tmp_path):
    path = fixture_path(method)
    if not path.exists():
        pytest.skip(f"no behaviour fixture for {machine_key()} (float32 sums differ across CPU kinds); "
                    f"record them on a trusted commit with python -m tests.behaviour --record")
    recorded = json.loads(path.read_text())
    now = run_method(method, tmp_path)
    diff = differences(recorded, now)
    assert not diff, f"{method} no longer computes what it did when recorded:\n" + "\n".join(diff[:10])


def test_the_comparison_sees_one_changed_number_and_one_changed_tensor():
    """A fixture differs from a copy with one test return nudged by 1e-9, or one state
    digest changed: each is reported, by event index and by file."""
    fixtures = sorted(fixture_path("terl").parent.glob("*.json"))
    if not fixtures:
        pytest.skip(f"no behaviour fixture for {machine_key()}")
    rec = json.loads(fixtures[0].read_text())
    assert differences(rec, copy.deepcopy(rec)) == []
    moved = copy.deepcopy(rec)
    i = next(j for j, e in enumerate(moved["events"]) if e["kind"] == "test")
    moved["events"][i]["return_mean"] += 1e-9
    (line,) = differences(rec, moved)
    assert line.startswith(f"event {i} (test") and "return_mean" in line
    other = copy.deepcopy(rec)
    name = next(k for k in other["state"] if k.endswith(".pt"))
    other["state"][name] = "0" * 20
    assert differences(rec, other) == [f"state {name}: {rec['state'][name]} recorded, {'0' * 20} now"]
    shorter = copy.deepcopy(rec)
    shorter["events"].pop()
    assert differences(rec, shorter) == [f"{len(rec['events'])} events recorded, {len(rec['events']) - 1} now"]


def test_every_fixture_folder_names_torch_the_isa_and_the_vendor():
    """An AMD EPYC and an Intel Xeon with the same ISA round float32 sums differently, so a
    folder keyed by torch and ISA alone would fail on the other vendor's machine."""
    import re

    from tests.behaviour import ROOT, cpu_vendor

    assert machine_key().endswith("-" + cpu_vendor()) and cpu_vendor() == cpu_vendor().lower()
    folders = [d.name for d in ROOT.iterdir() if d.is_dir()]
    assert folders, ROOT
    for name in folders:
        assert re.fullmatch(r"torch-[0-9.]+_[a-z0-9]+-[a-z0-9_]+-[a-z0-9]+", name), name
