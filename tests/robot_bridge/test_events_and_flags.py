"""--event parsing and the bridge's start-up errors: one clear line, exit 2 (in-process, before any bus)."""

from __future__ import annotations

import json

import pytest

from services.cli import main
from services.robot_bridge.events import EventError, ScheduledEvent, due, parse_event
from services.robot_bridge.pacing import Pacer
from tests.robot_bridge.fixtures import kitchen_dict


@pytest.mark.parametrize(("text", "expected"), [
    ("5:move:ladle:1.0,2.0,0.8", ScheduledEvent(5_000_000_000, "move", "ladle", (1.0, 2.0, 0.8))),
    ("0.25:remove:cup", ScheduledEvent(250_000_000, "remove", "cup")),
    ("3:spill:pot", ScheduledEvent(3_000_000_000, "spill", "pot")),
    ("1:grip_fail:ladle", ScheduledEvent(1_000_000_000, "grip_fail", "ladle")),
])
def test_events_parse(text, expected):
    assert parse_event(text) == expected


@pytest.mark.parametrize(("text", "message"), [
    ("remove:ladle", "expected T:KIND:ARGS"),
    ("x:remove:ladle", "time 'x' is not seconds or stepK+seconds"),
    ("-1:remove:ladle", "must be >= 0"),
    ("1:explode:ladle", "kind 'explode'"),
    ("1:move:ladle", "expected T:move:OBJ:x,y,z"),
    ("1:move:ladle:1,2", "is not x,y,z"),
    ("1:remove:ladle:extra", "expected T:remove:OBJ"),
    ("1:spill:", "expected T:spill:OBJ"),
])
def test_bad_events_are_explained(text, message):
    with pytest.raises(EventError) as err:
        parse_event(text)
    assert message in str(err.value) and text in str(err.value)


def test_due_events_come_out_once_in_time_order():
    events = [parse_event("2:spill:pot"), parse_event("1:remove:cup"), parse_event("3:remove:ladle")]
    assert [e.object for e in due(events, 2_000_000_000)] == ["cup", "pot"]
    assert due(events, 2_500_000_000) == []
    assert [e.object for e in events] == ["ladle"]


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "kitchen.json"
    path.write_text(json.dumps(kitchen_dict()))
    return path


@pytest.mark.parametrize(("args", "message"), [
    (["--event", "1:explode:ladle"], "--event '1:explode:ladle': kind 'explode'"),
    (["--event", "1:remove:spoon", "--scene", "{scene}"], "the scene has no object 'spoon'"),
    (["--event", "1:remove:ladle"], "--event needs --scene"),
    (["--scene", "{missing}"], "cannot read file"),
    (["--scene", "{bad}"], "$.objects[0].properties"),
    (["--speed", "-1"], "--speed -1.0: must be >= 0"),
    (["--rate", "0"], "--rate 0.0: must be > 0"),
    (["--faults", "{bad_faults}", "--scene", "{scene}"], "--faults"),
    (["--state", "{bad_faults}"], "--state needs --backend sim and --scene"),
    (["--state", "{bad_faults}", "--scene", "{scene}"], "faults.json: not a bridge checkpoint"),
])
def test_bad_flags_and_files_exit_2_with_one_line(args, message, scene_file, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    data = kitchen_dict()
    data["objects"][0]["properties"]["mass"] = "heavy"
    bad.write_text(json.dumps(data))
    bad_faults = tmp_path / "faults.json"
    bad_faults.write_text('{"align_error_rad": "a lot"}')
    paths = {"scene": scene_file, "missing": tmp_path / "none.json", "bad": bad, "bad_faults": bad_faults}
    argv = ["bridge", *(a.format(**paths) for a in args), "-e", "tcp/127.0.0.1:1"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("tamp bridge: ") and message in err


def test_pacer_runs_at_the_speed_factor_and_flat_out_only_while_busy():
    pacer = Pacer(2.0, now_s=0.0)
    assert pacer.wait_s(0.02, busy=False, now_s=0.0) == pytest.approx(0.01)
    fast = Pacer(0.0, now_s=0.0)
    assert fast.wait_s(0.02, busy=True, now_s=0.0) == 0.0
    assert fast.wait_s(0.02, busy=False, now_s=0.0) == pytest.approx(0.02)  # idle: real time
    late = Pacer(1.0, now_s=0.0)
    assert late.wait_s(0.02, busy=False, now_s=10.0) == pytest.approx(0.0)  # far behind: no burst later
    assert late.wait_s(0.02, busy=False, now_s=10.0) <= 0.02


def test_an_event_pinned_to_a_step_counts_from_when_the_robot_begins_it():
    from services.robot_bridge.events import arm, due

    events = [parse_event("step2+1.5:remove:cup"), parse_event("3:spill:pot")]
    assert events[0].after_step == 2 and "step 2 + 1.50 s" in events[0].describe()
    assert [e.kind for e in due(list(events), 10 * 10**9)] == ["spill"], "not before its step begins"
    armed = arm(arm(events, 0, 4 * 10**9), 1, 7 * 10**9)  # step 1 began at 4 s, step 2 at 7 s
    assert [(e.kind, e.at_ns, e.after_step) for e in armed] == [("remove", 8_500_000_000, None),
                                                                ("spill", 3 * 10**9, None)]
    assert arm(armed, 1, 20 * 10**9) == armed, "armed once: a replan's step 2 does not move it again"
    with pytest.raises(EventError, match="stepK"):
        parse_event("stepX+1:remove:cup")
