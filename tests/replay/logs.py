"""Synthetic episode logs for replay and view tests, written by the recorder's own writer."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from services.bus.session import attachment_for
from services.kernel import messages as m
from services.kernel.step import Step
from services.recorder.episode_writer import EpisodeWriter
from tests.motion.worlds import scene

SEC = 1_000_000_000


def write_log(path: Path, entries: Iterable[tuple[str, m.Message, str, int, int]], *,
              finish: bool = True, flush_every: int = 0) -> Path:
    """Write (key, message, sender, log_time_ns, stamp_ns) entries; seqs count per (key, sender).

    flush_every: close a chunk after every that many messages (as the recorder does over time).
    """
    seqs: dict[tuple[str, str], int] = {}
    with path.open("wb") as f:
        writer = EpisodeWriter(f, scene_name="test")
        for key, msg, sender, log_ns, stamp_ns in entries:
            seq = seqs.get((key, sender), 0)
            seqs[(key, sender)] = seq + 1
            msg.header = m.Header(sender=sender, seq=seq, stamp_ns=stamp_ns)
            result = writer.add_sample(key, m.encode(msg), attachment_for(msg.header), log_ns)
            assert result == "written", (key, result)
            if flush_every and sum(seqs.values()) % flush_every == 0:
                writer.flush()
        if finish:
            writer.finish()
        else:
            writer.flush()
    return path


def toy_motion_reply(request: m.MotionRequest) -> m.MotionReply:
    """A stand-in motion planner: deterministic, depends on every part of the request it reads."""
    r = request.world.robot
    return m.MotionReply(request_id=request.request_id, step=request.step, feasible=request.seed % 2 == 0,
                         trajectory=m.Trajectory(base=[(r.x, r.y, r.theta),
                                                       (r.x + 0.1 * request.seed, r.y, 0.5)]),
                         end_robot=m.BaseState(r.x + 0.1 * request.seed, r.y, 0.5), request=request)


def motion_request(i: int) -> m.MotionRequest:
    return m.MotionRequest(request_id=f"r{i}", step=Step.parse("ungrip ladle"), mode="simulate", seed=i,
                           world=m.MotionWorld(scene=scene([]), robot=m.BaseState(0.1 * i, 0.2, 0.0),
                                               arm=m.ArmState(), objects=[]))


def motion_log(path: Path, n: int = 4, *, alter: int | None = None, finish: bool = True,
               make_reply=toy_motion_reply) -> Path:
    """A log of n request/reply pairs, reply ``alter`` changed after it was computed."""
    entries = []
    for i in range(n):
        request = motion_request(i)
        reply = make_reply(request)
        if i == alter:
            reply.trajectory.base[-1] = (reply.trajectory.base[-1][0] + 1e-9, *reply.trajectory.base[-1][1:])
        entries.append((m.MOTION_REQUEST.key, request, "planner", i * SEC // 10, i * SEC))
        entries.append((m.MOTION_REPLY.key, reply, "motion", i * SEC // 10 + 1, i * SEC + 1))
    return write_log(path, entries, finish=finish)
