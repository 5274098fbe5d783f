"""
MCAP log writer in the ros2 profile (ros2msg schemas, CDR messages), safe against crashes.

Layout: one channel per topic (its MCAP metadata from ``channel_metadata``, e.g. rosbag2's
``offered_qos_profiles``); the parameters of every node as metadata records at the start
(``cell``, ``needle``, ``rate_law``, ``sensor``, ``stage``, ``supervisor``).

Crash safety: with ``chunk_size=None`` every message is its own record, handed to the operating
system by one ``write`` as it is logged, so a SIGKILL loses nothing that was logged (the rosbag2
bags of :mod:`.bag` are written so).  With a chunk size, messages are grouped in compressed
chunks, each written and handed to the OS as soon as it is complete (and at the latest
``flush_interval_s`` of log time after its first message), so a SIGKILL loses the chunk in
progress.  The reader recovers what reached the disk in either case.  The file is closed properly
(with its summary and footer) on :meth:`McapLogWriter.close`, on leaving the context manager, at
interpreter exit (atexit) and on SIGINT/SIGTERM once :func:`install_signal_handlers` has been
called.

Messages may be plain dicts (CDR-encoded by :mod:`.cdr` from the schema's definitions; no ROS
needed), rclpy messages (serialised by rclpy itself; rclpy is imported only then) or CDR bytes.
"""

from __future__ import annotations

import atexit
import json
import os
import signal
import threading
from pathlib import Path
from typing import Any, Callable, Dict, Mapping, Optional

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from ..errors import ParameterError
from .cdr import encoder
from .mcap_unchunked import UnchunkedWriter
from .schemas import full_type_name, ros2msg_schema

#: 32 KiB: about 0.1 s of needle state + force at 1 kHz, the most a SIGKILL can lose.
DEFAULT_CHUNK_SIZE = 32 * 1024

LIBRARY = "cell_injection.recording"

_FULL_NAMES: Dict[str, str] = {}       # type name as given -> pkg/msg/Type


def metadata_record(params: Mapping[str, Any]) -> Dict[str, str]:
    """
    A parameter dict as an MCAP metadata record (str -> str).

    Strings stay as they are; everything else is JSON (numbers round-trip exactly, inf is
    ``Infinity``, None ``null``); nested dicts are flattened with dotted keys.
    """
    out: Dict[str, str] = {}

    def put(prefix, value):
        if isinstance(value, Mapping):
            for k, v in value.items():
                put(f"{prefix}.{k}" if prefix else str(k), v)
        elif isinstance(value, str):
            out[prefix] = value
        else:
            if hasattr(value, "item") and callable(value.item):      # numpy scalar
                value = value.item()
            if hasattr(value, "value") and not isinstance(value, (int, float)):   # enums
                value = value.value
            try:
                out[prefix] = json.dumps(value)
            except TypeError:
                out[prefix] = str(value)

    if not isinstance(params, Mapping):
        raise ParameterError("metadata", params, "",
                             "each record must be a mapping of parameter names to values")
    put("", params)
    return out


class _FlushingFile:
    """
    Unbuffered file: every write the MCAP writer makes reaches the OS at once.

    The writer only writes whole records (the header, metadata, finished chunks and their
    indexes, the summary), so the file on disk always ends at a record boundary or inside the
    record being written.
    """

    def __init__(self, path: Path, fsync: bool):
        self._raw = open(path, "wb", buffering=0)
        self._fsync = fsync
        self._pos = 0

    def write(self, data) -> int:
        n = self._raw.write(data)
        if n != len(data):                   # a partial write: the rest, until it is all out
            view = memoryview(data)[n:]
            while view:
                view = view[self._raw.write(view):]
        self._pos += len(data)
        if self._fsync:
            os.fsync(self._raw.fileno())
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self):
        pass

    def close(self):
        self._raw.close()


class McapLogWriter:
    """
    Write one injection log.

    ``metadata``: record name -> parameter dict (values converted with :func:`metadata_record`).
    ``chunk_size``: bytes per chunk, or None for no chunks (each message written at once).
    ``channel_metadata(topic, type_name)``: the metadata of a new channel (str -> str).
    """

    def __init__(self, path, metadata: Optional[Mapping[str, Mapping[str, Any]]] = None, *,
                 chunk_size: Optional[int] = DEFAULT_CHUNK_SIZE, flush_interval_s: float = 1.0,
                 compression: str = "zstd", fsync: bool = False,
                 channel_metadata: Optional[Callable[[str, str], Mapping[str, str]]] = None):
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise ParameterError("path", str(path), "", "its directory does not exist")
        if chunk_size is not None and (
            isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 256
        ):
            raise ParameterError(
                "chunk_size", chunk_size, "bytes", "must be None or an integer >= 256"
            )
        if not (isinstance(flush_interval_s, (int, float)) and flush_interval_s > 0):
            raise ParameterError("flush_interval_s", flush_interval_s, "s", "must be > 0")
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        if compression not in comp:
            raise ParameterError("compression", compression, "", f"must be one of {sorted(comp)}")
        records = {}
        for name, params in (metadata or {}).items():
            if not isinstance(name, str) or not name:
                raise ParameterError(
                    "metadata", name, "", "record names must be non-empty strings"
                )
            records[name] = metadata_record(params)

        self._lock = threading.RLock()
        self._writing_thread: Optional[int] = None
        self._deferred: list = []        # actions a signal handler postponed until a write ends
        self._closed = False
        self._file = _FlushingFile(self.path, fsync)
        if chunk_size is None:
            self._writer = UnchunkedWriter(self._file)      # the bytes mcap's Writer writes
        else:
            self._writer = Writer(self._file, chunk_size=chunk_size, compression=comp[compression])
        self._writer.start(profile="ros2", library=LIBRARY)
        self._channel_metadata = channel_metadata
        self._schemas: Dict[str, int] = {}
        self._channels: Dict[str, tuple] = {}
        self.topic_counts: Dict[str, int] = {}        # topic -> messages logged
        self.first_stamp_ns: Optional[int] = None     # smallest / largest log time so far
        self.last_stamp_ns: Optional[int] = None
        self._chunk_size = chunk_size
        self._flush_interval_ns = int(flush_interval_s * 1e9)
        self._chunk_first_ns: Optional[int] = None
        self._chunk_pos = self._file.tell()
        self.message_count = 0
        for name, record in records.items():
            self._writer.add_metadata(name, record)
        atexit.register(self.close)

    # --- writing ---------------------------------------------------------------------------
    def add_metadata(self, name: str, params: Mapping[str, Any]):
        if not isinstance(name, str) or not name:
            raise ParameterError("name", name, "", "must be a non-empty string")
        record = metadata_record(params)
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name, record)

    def write(self, topic: str, type_name: str, message, stamp_ns: int):
        """
        Log one message.

        ``message``: a dict of the type's fields, an rclpy message, or its CDR bytes as a raw
        subscription delivers them (written as they are).
        """
        if not isinstance(topic, str) or not topic:
            raise ParameterError("topic", topic, "", "must be a non-empty string")
        full = _FULL_NAMES.get(type_name) if type(type_name) is str else None
        if full is None:
            full = full_type_name(type_name)
            if type(type_name) is str:
                _FULL_NAMES[type_name] = full
        if type(stamp_ns) is not int or stamp_ns < 0:
            try:
                ok = not isinstance(stamp_ns, bool) and int(stamp_ns) == stamp_ns \
                    and stamp_ns >= 0
            except (TypeError, ValueError, OverflowError):
                ok = False
            if not ok:
                raise ParameterError("stamp_ns", stamp_ns, "ns", "must be a non-negative integer")
            stamp_ns = int(stamp_ns)
        with self._lock:
            if self._closed:
                self._check_open()
            self._writing_thread = threading.get_ident()
            try:
                channel_id, channel_type = self._channels.get(topic) or self._channel(topic, full)
                if channel_type != full:
                    raise ParameterError("type_name", type_name, "",
                                         f"topic {topic!r} already carries {channel_type}")
                data = _encode_dict(full, message) if type(message) is dict \
                    else self._serialise(full, message)
                self._writer.add_message(channel_id, stamp_ns, data, stamp_ns)
                self.message_count += 1
                self.topic_counts[topic] = self.topic_counts.get(topic, 0) + 1
                if self.first_stamp_ns is None or stamp_ns < self.first_stamp_ns:
                    self.first_stamp_ns = stamp_ns
                if self.last_stamp_ns is None or stamp_ns > self.last_stamp_ns:
                    self.last_stamp_ns = stamp_ns
                if self._chunk_size is not None:
                    self._after_add(stamp_ns)
            finally:
                self._writing_thread = None
        while self._deferred:
            self._deferred.pop(0)()

    def flush(self):
        """End the chunk in progress and hand it to the OS now."""
        with self._lock:
            if not self._closed:
                self._writer.flush()
                self._chunk_first_ns = None
                self._chunk_pos = self._file.tell()

    def close(self):
        """Write the summary and footer and close the file.  Safe to call more than once."""
        if self._closed:
            return
        if self.defer_if_writing(self.close):
            return
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._before_finish()
                self._writer.finish()
            finally:
                self._file.close()
                atexit.unregister(self.close)

    def defer_if_writing(self, action: Callable[[], Any]) -> bool:
        """
        Postpone ``action`` to the end of a write this thread is in the middle of.

        A signal handler runs between two bytecodes of the main thread, possibly inside
        :meth:`write`; closing the file there would cut a record in two.
        """
        if self._writing_thread == threading.get_ident():
            self._deferred.append(action)
            return True
        return False

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # --- internals -------------------------------------------------------------------------
    def _before_finish(self):
        """Hook: the last records of the data section (the file is still open)."""

    def _check_open(self):
        if self._closed:
            raise ParameterError("path", str(self.path), "", "the log is already closed")

    def _channel(self, topic: str, full: str):
        ch = self._channels.get(topic)
        if ch is None:
            if full not in self._schemas:
                text = ros2msg_schema(full)
                self._schemas[full] = self._writer.register_schema(
                    full, SchemaEncoding.ROS2, text.encode()
                )
            meta = dict(self._channel_metadata(topic, full)) if self._channel_metadata else {}
            channel_id = self._writer.register_channel(
                topic, MessageEncoding.CDR, self._schemas[full], metadata=meta
            )
            ch = self._channels[topic] = (channel_id, full)
        return ch

    def _serialise(self, full: str, message) -> bytes:
        if type(message) is dict:                 # the common case, without the ABC check
            return _encode_dict(full, message)
        if isinstance(message, (bytes, bytearray, memoryview)):
            return bytes(message)                 # already CDR (a raw subscription's bytes)
        if isinstance(message, Mapping):
            return _encode_dict(full, message)
        if hasattr(type(message), "get_fields_and_field_types"):     # an rclpy message
            from rclpy.serialization import serialize_message       # lazy: ROS only when used
            return serialize_message(message)
        raise ParameterError("message", type(message).__name__, "",
                             "must be a dict, an rclpy message or CDR bytes")

    def _after_add(self, stamp_ns: int):
        if self._chunk_size is None:
            return                            # every message is already on its way to the disk
        pos = self._file.tell()
        if pos != self._chunk_pos:            # the writer has just written out a full chunk
            self._chunk_pos = pos
            self._chunk_first_ns = None
            return
        if self._chunk_first_ns is None:
            self._chunk_first_ns = stamp_ns
        elif stamp_ns - self._chunk_first_ns >= self._flush_interval_ns:
            self.flush()


def _encode_dict(full: str, message) -> bytes:
    try:
        return encoder(full)(message)
    except Exception as e:                                           # noqa: BLE001
        raise ParameterError("message", type(message).__name__, "",
                             f"cannot be encoded as {full}: {e}") from e


def install_signal_handlers(*writers: McapLogWriter, signals=(signal.SIGINT, signal.SIGTERM)):
    """
    Close the writers on SIGINT/SIGTERM, then pass the signal on.

    The previous handler still runs afterwards (Python's default SIGINT handler raises
    KeyboardInterrupt; a default SIGTERM terminates the process with the signal), so the program
    behaves as before apart from the logs being closed.  Must be called from the main thread.
    Returns a function that restores the previous handlers.
    """
    previous = {}

    def handler(signum, frame):
        for w in writers:
            if w.defer_if_writing(lambda: handler(signum, None)):
                return          # handled again, from the top, when that write has finished
        for w in writers:
            try:
                w.close()
            except Exception:                                        # noqa: BLE001
                pass            # a broken log must not stop the signal from acting
        prev = previous.get(signum, signal.SIG_DFL)
        if callable(prev):
            prev(signum, frame)
        elif prev == signal.SIG_DFL:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        # SIG_IGN: the program ignored this signal before; keep ignoring it

    for s in signals:
        previous[s] = signal.getsignal(s)
        signal.signal(s, handler)

    def restore():
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)

    return restore
