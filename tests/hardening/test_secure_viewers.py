"""The viewers under the secure profile: read-only users, and catching up on the latest state through the ACL.

Same set-up as test_secure.py (a real router in a thread from the profile's router.json5,
real sessions from its client files): `tamp view --live` runs as ``view`` and `tamp foxglove`
as ``foxglove``; neither may put anything a service reads, both may ask for the latest state,
and only the user that may write a key may answer for it.
"""

from __future__ import annotations

import pytest
import zenoh

from services.bus.latest import LatestSamples, fetch_latest
from services.bus.secure import SERVICES, SecureProfile
from tests.hardening.test_secure import TIMEOUT_S, Inbox, open_as, profile, put_until_heard  # noqa: F401
from tests.netutil import wait_until

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("viewer", ["view", "foxglove"])
def test_a_viewer_may_subscribe_but_not_publish(profile: SecureProfile, viewer: str) -> None:  # noqa: F811
    assert viewer in SERVICES
    watcher, bridge, planner = open_as(profile, viewer), open_as(profile, "bridge"), open_as(profile, "planner")
    try:
        at_bridge, at_viewer = Inbox(), Inbox()
        bridge.declare_subscriber("tamp/**", at_bridge)
        watcher.declare_subscriber("tamp/**", at_viewer)
        put_until_heard(planner, "tamp/episode/status", b"status", at_viewer, f"the planner's status at {viewer}")
        for key in ("tamp/robot/command", "tamp/plan", "tamp/world/state", "tamp/viz/transforms"):
            watcher.put(key, f"{viewer} says".encode())
        planner.put("tamp/plan", b"marker")  # after the viewer's puts: once it is here, they would be too
        wait_until(lambda: b"marker" in at_bridge.payloads("tamp/plan"), TIMEOUT_S, "the planner's marker")
        assert not [p for _, p in at_bridge.items if p.startswith(viewer.encode())]
    finally:
        for session in (watcher, bridge, planner):
            session.close()


def test_a_viewer_catches_up_on_what_the_planner_may_answer_for(profile: SecureProfile) -> None:  # noqa: F811
    planner, mocap, view = open_as(profile, "planner"), open_as(profile, "mocap"), open_as(profile, "view")
    foxglove = open_as(profile, "foxglove")
    kept: list[LatestSamples] = []
    try:
        for session, key, payload in ((planner, "tamp/plan", b"the plan"), (mocap, "tamp/world/state", b"world"),
                                      (mocap, "tamp/plan", b"mocap's forged plan"),
                                      (foxglove, "tamp/episode/status", b"foxglove's forged status")):
            latest = LatestSamples(session)
            latest.keep(key, payload, None, str(zenoh.Encoding.APPLICATION_JSON))
            kept.append(latest)

        def answers() -> dict[str, set[bytes]]:
            out: dict[str, set[bytes]] = {}
            for sample in fetch_latest(view, timeout_s=1.0):
                out.setdefault(sample.key, set()).add(sample.payload)
            return out

        wait_until(lambda: {"tamp/plan", "tamp/world/state"} <= set(answers()), TIMEOUT_S,
                   "the planner's plan and mocap's world state answered to the view")
        got = answers()
        assert got["tamp/plan"] == {b"the plan"}  # mocap may not write tamp/plan: its answer never arrives
        assert "tamp/episode/status" not in got  # nor foxglove's, which may write nothing
    finally:
        for latest in kept:
            latest.close()
        for session in (planner, mocap, view, foxglove):
            session.close()


def test_tamp_up_secure_reaches_the_goal_and_the_view_user_draws_it(tmp_path) -> None:
    """`tamp up --secure --view-save`: every service's output gets through the ACL to the recorder, and the
    viewer, running as the read-only ``view`` user, draws the episode. (One episode for both: the viewer is
    one more client of the router, and the recorder's and the services' rules are the same without it.)"""
    import rerun as rr

    from tests.integration.episode import run_up
    from tests.netutil import free_port

    live = tmp_path / "live.rrd"
    episode = run_up("soup_demo1", tmp_path / "secure.mcap", "--secure", "--view-save", str(live),
                     endpoint=f"tls/127.0.0.1:{free_port()}")
    assert episode.code == 0, episode.out[-4000:]
    assert "view up" in episode.out and "goal holds" in episode.out
    # A key missing from WRITE_KEYS would be dropped silently by the router and be missing here.
    expected = {"tamp/scene", "tamp/task", "tamp/plan", "tamp/episode/status", "tamp/motion/request",
                "tamp/motion/reply", "tamp/robot/command", "tamp/robot/state", "tamp/robot/feedback",
                "tamp/sim/clock", "tamp/mocap/frame", "tamp/world/state", "tamp/viz/transforms"}
    assert expected <= episode.topics, f"missing under the ACL: {sorted(expected - episode.topics)}"
    paths = {chunk.entity_path for chunk in rr.chunk.RrdReader(live).stream()}
    for path in ("/world/objects/ladle/shape", "/world/robot/urdf/base_link", "/world/plan/steps/00/base", "/plan",
                 "/logs/planner"):
        assert path in paths, f"{path} missing under the secure profile: {sorted(paths)[:40]}"
