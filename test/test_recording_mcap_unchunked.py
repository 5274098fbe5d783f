"""
The unchunked MCAP writer against mcap's own ``Writer(use_chunking=False)``, byte for byte.

The log writer (and so every bag) writes unchunked files with
:class:`~cell_injection.recording.mcap_unchunked.UnchunkedWriter`; the file must be exactly the
one mcap's writer makes for the same calls: same records, statistics, indexes, summary offsets
and CRCs (mcap's reader checks the latter; a decoded comparison would not see a stray byte).
"""

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from cell_injection.recording.mcap_unchunked import UnchunkedWriter


def _script(rng):
    """A random sequence of writer calls: schemas, channels, messages, metadata, in any order."""
    calls = [("start", "ros2", "cell_injection.recording")]
    schemas, channels = 0, 0
    for _ in range(int(rng.integers(0, 300))):
        pick = rng.integers(0, 20)
        if pick == 0 or schemas == 0:
            schemas += 1
            calls.append(("schema", f"pkg/msg/T{schemas}", "ros2msg",
                          bytes(rng.integers(0, 256, rng.integers(0, 40), dtype=np.uint8))))
        elif pick == 1 or channels == 0:
            channels += 1
            meta = {f"k{j}": "v" * int(rng.integers(0, 5)) for j in range(rng.integers(0, 3))}
            calls.append(("channel", f"/topic{channels}", "cdr",
                          int(rng.integers(0, schemas + 1)), meta))
        elif pick == 2:
            calls.append(("metadata", f"rec{len(calls)}",
                          {"a": "1", "b\u00e9": "x" * int(rng.integers(0, 30))}))
        else:
            t = int(rng.integers(0, 2**63))
            calls.append(("message", int(rng.integers(1, channels + 1)), t,
                          bytes(rng.integers(0, 256, rng.integers(0, 120), dtype=np.uint8)),
                          int(rng.integers(0, 2**63)), int(rng.integers(0, 2**32))))
    return calls


def _play(writer, calls):
    for c in calls:
        if c[0] == "start":
            writer.start(profile=c[1], library=c[2])
        elif c[0] == "schema":
            writer.register_schema(c[1], c[2], c[3])
        elif c[0] == "channel":
            writer.register_channel(c[1], c[2], c[3], metadata=c[4])
        elif c[0] == "metadata":
            writer.add_metadata(c[1], c[2])
        else:
            writer.add_message(c[1], log_time=c[2], data=c[3], publish_time=c[4],
                               sequence=c[5])
    writer.finish()


@pytest.mark.parametrize("seed", range(12))
def test_unchunked_writer_writes_the_bytes_mcap_writes(seed):
    calls = _script(np.random.default_rng(seed))
    ours, theirs = io.BytesIO(), io.BytesIO()
    _play(UnchunkedWriter(ours), calls)
    _play(Writer(theirs, use_chunking=False), calls)
    assert ours.getvalue() == theirs.getvalue()
    # and mcap's reader takes it, summary and CRCs included
    reader = make_reader(io.BytesIO(ours.getvalue()), validate_crcs=True)
    summary = reader.get_summary()
    n = sum(c[0] == "message" for c in calls)
    assert summary.statistics.message_count == n
    assert sum(1 for _ in reader.iter_messages()) == n


def test_empty_file_is_the_one_mcap_writes():
    ours, theirs = io.BytesIO(), io.BytesIO()
    _play(UnchunkedWriter(ours), [("start", "", "")])
    _play(Writer(theirs, use_chunking=False), [("start", "", "")])
    assert ours.getvalue() == theirs.getvalue()
