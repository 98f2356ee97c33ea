"""The live view's pieces: the same drawing as the log view message for message, and catching up over a real bus."""

from __future__ import annotations

import signal

import pyarrow as pa
import pytest
import rerun as rr

from services.bus.config import BusOptions, build_config
from services.bus.latest import fetch_latest
from services.bus.session import Bus
from services.cli import main
from services.kernel import messages as m
from services.recorder.logfile import read_messages
from services.replay.live_feed import LiveFeed
from services.replay.view import build_view
from services.replay.view_drawing import APP_ID
from services.replay.view_live import LIVE_KEYS, LiveView
from tests.netutil import holds_within, router_in_thread, wait_until
from tests.replay import test_view as tv
from tests.replay.logs import SEC, write_log


def _recordings(tmp_path, log):
    """The log view's recording and the live view's, of the same messages in the same order."""
    messages = list(read_messages(log))
    batch, live = tmp_path / "batch.rrd", tmp_path / "live.rrd"
    rec = rr.RecordingStream(APP_ID)
    rec.save(str(batch))
    build_view(messages, rec)
    rec.flush()
    rec.disconnect()
    rec = rr.RecordingStream(APP_ID)
    rec.save(str(live))
    view = LiveView(rec)
    for logged in messages:
        view.draw(logged)
    view.finish()
    rec.flush()
    rec.disconnect()
    return tv._columns(batch), tv._columns(live)


def _rows(batches, column: str) -> list[tuple[int, object]]:
    """(sim time ns, value) of every row of a component column, in time order."""
    rows = []
    for batch in batches:
        if column in batch.schema.names and "sim_time" in batch.schema.names:
            times = batch.column("sim_time").cast(pa.int64()).to_pylist()
            rows += [(t, v) for t, v in zip(times, batch.column(column).to_pylist(), strict=True) if v is not None]
    return sorted(rows, key=lambda r: r[0])


def test_the_live_view_draws_an_episode_as_the_log_view_does(tmp_path):
    batch, live = _recordings(tmp_path, tv._episode(tmp_path))
    assert set(live) == set(batch)
    for path in ("/world/robot", "/world/objects/ladle", "/world/robot/lift"):
        assert _rows(live[path], "Transform3D:translation") == _rows(batch[path], "Transform3D:translation"), path
    assert sorted(map(str, tv._instances(live["/plan"], "text"))) == \
        sorted(map(str, tv._instances(batch["/plan"], "text")))


def test_the_live_audit_turns_the_lane_red_as_the_log_views_does(tmp_path):
    entries = [(m.SCENE.key, m.SceneMsg(episode_id="e", scene=tv._scene()), "planner", 0, 0)]
    for i in range(30):  # the base into the table for a second, as in test_view
        t = SEC + i * SEC // 10
        y = 1.8 if 10 <= i < 20 else 0.5
        entries.append((m.ROBOT_STATE.key, m.RobotState(base=m.BaseState(2.0, y, 0.0), arm=m.ArmState()),
                        "bridge", t, t))
    batch, live = _recordings(tmp_path, write_log(tmp_path / "hit.mcap", entries))
    assert set(live) == set(batch)
    lane = [row[0] for _, row in _rows(live["/contact"], "StateChange:state")]
    assert lane == ["clear", "collision", "clear"]
    assert _rows(live["/contact"], "StateChange:state") == _rows(batch["/contact"], "StateChange:state")
    color = "Mesh3D:albedo_factor"
    assert _rows(live["/world/robot/urdf/base_link"], color) == _rows(batch["/world/robot/urdf/base_link"], color)
    audit = _rows(live["/logs/audit"], "TextLog:text")
    assert audit == _rows(batch["/logs/audit"], "TextLog:text") and "base_link with table" in str(audit)


def _take(feed: LiveFeed, count: int, timeout_s: float = 10.0) -> list:
    """The next ``count`` queued messages (fails after ``timeout_s``)."""
    out: list = []

    def taken() -> bool:
        while len(out) < count and not feed.messages.empty():
            out.append(feed.messages.get_nowait())
        return len(out) >= count

    assert holds_within(taken, timeout_s), f"only {len(out)} of {count} messages: {[x.topic for x in out]}"
    return out


@pytest.mark.integration
def test_a_late_joiner_catches_up_on_the_latest_state_once(tmp_path):
    with router_in_thread() as endpoint:
        planner = Bus("planner", build_config(BusOptions(connect=[endpoint])))
        viewer = Bus("view", build_config(BusOptions(connect=[endpoint])))
        try:
            planner.publish(m.SCENE, m.SceneMsg(episode_id="e", scene=tv._scene()))
            for state in ("planning", "executing"):
                planner.publish(m.EPISODE_STATUS, m.EpisodeStatus(episode_id="e", state=state))
            planner.log("info", "not kept: logs are not state")
            # the planner's queryables take a moment to reach the router (an episode's were declared long before)
            wait_until(lambda: len(fetch_latest(viewer.session, timeout_s=0.5)) >= 2, 30.0,
                       "the planner's latest samples to answer", poll_s=0.05)
            feed = LiveFeed(viewer, LIVE_KEYS)
            feed.start()
            caught = _take(feed, 2)
            assert [c.topic for c in caught] == [m.SCENE.key, m.EPISODE_STATUS.key]  # the scene first
            assert m.decode(caught[1].data, m.EpisodeStatus).state == "executing"  # the latest, not every one
            assert (caught[1].sender, caught[1].seq) == ("planner", 1) and feed.caught_up == 2
            planner.publish(m.EPISODE_STATUS, m.EpisodeStatus(episode_id="e", state="succeeded"))
            [live] = _take(feed, 1)
            assert m.decode(live.data, m.EpisodeStatus).state == "succeeded"
            # asking again: the answers were delivered already (live or caught up): nothing is queued twice
            feed.catch_up(fetch_latest(viewer.session))
            # a sample of the planner's still in flight comes before a later one of its own: wait for that one
            planner.publish(m.EPISODE_STATUS, m.EpisodeStatus(episode_id="e", state="failed"))
            [marker] = _take(feed, 1)
            assert m.decode(marker.data, m.EpisodeStatus).state == "failed", "a sample was queued twice"
            assert feed.messages.empty() and feed.caught_up == 2
        finally:
            viewer.close()
            planner.close()


@pytest.mark.integration
def test_tamp_view_live_draws_a_tamp_replay_as_tamp_view_draws_its_log(tmp_path):
    """Real processes: `tamp view --live --save` on the bus, `tamp replay` of a log onto it; then the log view."""
    from tests.recorder.harness import client_bus, router, tamp

    log = tv._episode(tmp_path)
    live, logged = tmp_path / "live.rrd", tmp_path / "log.rrd"
    with router() as endpoint, client_bus("probe", endpoint) as probe:
        view = tamp("view", "--live", "--connect", endpoint, "--save", str(live))
        try:
            assert not probe.wait_for_services({"view"}, timeout_s=60), "the live view never came up"
            played = tamp("replay", str(log), "--rate", "4", "-e", endpoint, "-q")
            assert played.wait(60) == 0, played.communicate()[1]
        finally:
            view.send_signal(signal.SIGINT)
            _, err = view.communicate(timeout=60)
    assert view.returncode == 0, err
    assert "drew" in err and f"wrote {live}" in err
    assert main(["view", str(log), "--save", str(logged)]) == 0
    ours, theirs = tv._columns(live), tv._columns(logged)
    assert set(ours) == set(theirs)
    for path in ("/world/robot", "/world/objects/ladle"):
        assert _rows(ours[path], "Transform3D:translation") == _rows(theirs[path], "Transform3D:translation")
