"""The executive's mailbox keeps the motion replies no wait has taken yet within a bound."""

from __future__ import annotations

from services.kernel import messages as m
from services.planner.mailbox import UNCLAIMED_REPLIES_KEPT, Mailbox


def _reply(request_id: str) -> m.MotionReply:
    return m.MotionReply(request_id=request_id, step="ungrip cup", feasible=True)


def test_unclaimed_replies_are_kept_within_a_bound_and_the_awaited_one_is_taken():
    """Replies no wait takes (copies answering a request sent again, replies after their wait gave up)
    were kept for the life of the planner; the newest UNCLAIMED_REPLIES_KEPT now are."""
    box = Mailbox()
    for i in range(3 * UNCLAIMED_REPLIES_KEPT):
        box.on_motion_reply(_reply(f"stale{i}"))
    box.on_motion_reply(_reply("awaited"))  # came in before its wait began: the request was just sent
    assert box.wait_reply("awaited", 0.0).request_id == "awaited"
    total = 3 * UNCLAIMED_REPLIES_KEPT
    kept = [i for i in range(total) if box.wait_reply(f"stale{i}", 0.0) is not None]
    assert kept == list(range(total - UNCLAIMED_REPLIES_KEPT + 1, total)), "the newest are kept, the rest dropped"


def test_a_reply_sent_twice_is_taken_once_per_wait():
    box = Mailbox()
    box.on_motion_reply(_reply("r0"))
    box.on_motion_reply(_reply("r0"))  # motion answered a copy of the request from memory
    assert box.wait_reply("r0", 0.0) is not None
    assert box.wait_reply("r0", 0.0) is None
