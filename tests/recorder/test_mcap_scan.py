"""services.recorder.mcap_scan against mcap's own StreamReader, the second reader of the same files.

On a complete log, and on every kind of cut a killed recorder leaves, the scan yields the Schema, Channel,
Message and Metadata records StreamReader(validate_crcs=True) yields, field by field, and fails where it
fails. On bit flips and splices it yields the same, or
- fails after a prefix of what StreamReader yields (StreamReader reads a record's fields past a damaged
  length; the scan takes the length as the record's end, as the MCAP specification says), or
- goes on where StreamReader failed on a record it does not need (the header, a message index, the
  summary: the scan skips them by their length), with the records of the undamaged log.
Never a record StreamReader would not give.
"""

from __future__ import annotations

import io
import random
from pathlib import Path

import pytest
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from services.recorder.mcap_scan import McapDamage, scan
from tests.fuzz.test_fuzz_logs import LOG
from tests.tiers import examples

KINDS = (Schema, Channel, Message, Metadata)


def _theirs(data: bytes) -> tuple[list, bool]:
    out = []
    try:
        for record in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            if isinstance(record, KINDS):
                out.append(record)
    except Exception:  # any damage: what was read before it counts
        return out, False
    return out, True


def _ours(data: bytes, path: Path) -> tuple[list, bool]:
    path.write_bytes(data)
    out = []
    try:
        for record in scan(path):
            out.append(record)
    except Exception:
        return out, False
    return out, True


def test_a_complete_log_gives_mcaps_records(tmp_path):
    theirs, whole = _theirs(LOG)
    ours, ours_whole = _ours(LOG, tmp_path / "log.mcap")
    assert whole and ours_whole
    assert ours == theirs
    assert sum(isinstance(r, Message) for r in ours) > 20 and any(isinstance(r, Metadata) for r in ours)


def test_a_log_cut_anywhere_gives_mcaps_records_up_to_the_cut(tmp_path):
    rng = random.Random(7)
    cuts = sorted({rng.randrange(len(LOG)) for _ in range(examples(300))} | {0, 8, len(LOG) - 1})
    for cut in cuts:
        theirs, their_whole = _theirs(LOG[:cut])
        ours, our_whole = _ours(LOG[:cut], tmp_path / "cut.mcap")
        assert (ours, our_whole) == (theirs, their_whole), cut
        assert not our_whole, cut


@pytest.mark.parametrize("kind", ["flip", "splice"])
def test_a_damaged_log_gives_mcaps_records_or_a_prefix_of_them_and_an_error(tmp_path, kind):
    """A flip is one bit: where StreamReader fails and the scan goes on, the scan's further records are the
    undamaged log's (the bit was in a record the scan skips). A splice drops a range of bytes: past
    StreamReader's failure the scan's records are the log's after the cut, so only the common part is
    compared."""
    rng = random.Random(kind)
    original, _ = _theirs(LOG)
    same = 0
    for _ in range(examples(300)):
        data = bytearray(LOG)
        if kind == "flip":
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        else:
            i, j = rng.randrange(len(data)), rng.randrange(len(data))
            data = data[:i] + data[j:]
        theirs, their_whole = _theirs(bytes(data))
        ours, our_whole = _ours(bytes(data), tmp_path / "damaged.mcap")
        if (ours, our_whole) == (theirs, their_whole):
            same += 1
        elif len(ours) < len(theirs) or (len(ours) == len(theirs) and not our_whole):
            assert not our_whole and theirs[:len(ours)] == ours
        else:
            assert not their_whole and ours[:len(theirs)] == theirs
            if kind == "flip":
                assert ours[len(theirs):] == original[len(theirs):len(ours)]
    assert same > 0


def test_an_empty_or_foreign_file_is_damage(tmp_path):
    for data in (b"", b"not an mcap file at all"):
        with pytest.raises(McapDamage):
            _ = list(scan(_write(tmp_path / "x.mcap", data)))


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path
