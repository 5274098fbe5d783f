"""
An MCAP writer for files without chunks, byte for byte what ``mcap.writer.Writer`` writes.

``mcap.writer.Writer(stream, use_chunking=False)`` builds each message record through a
``Message`` dataclass and a ``RecordBuilder`` (a dozen Python calls per message).  The logs of
:mod:`.bag` are unchunked and hold about 3000 messages per second of run, so this writer packs a
message record with one precompiled ``struct.Struct`` and hands it to the stream in one write.
Every other record (header, schemas, channels, metadata, data end, the summary section and the
footer) is written by ``mcap.records`` exactly as mcap's writer does, with the same statistics,
indexes, summary offsets and CRCs (mcap's defaults: every index type, repeated schemas and
channels, statistics, summary offsets, summary CRC, no data-section CRC).  A test compares the
files of the two writers for the same calls.
"""

from __future__ import annotations

import struct
import zlib
from typing import Dict, List

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC

#: opcode, record length, channel id, sequence, log time, publish time (then the data)
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE.size - 9
_FOOTER_CRC_PREFIX = struct.Struct("<BQQQ")


class UnchunkedWriter:
    """The part of ``mcap.writer.Writer``'s interface the log writer uses, without chunks."""

    def __init__(self, stream):
        self._stream = stream
        self._builder = RecordBuilder()
        self._schemas: Dict[int, Schema] = {}
        self._channels: Dict[int, Channel] = {}
        self._metadata_indexes: List[MetadataIndex] = []
        self._metadata_count = 0
        self._message_count = 0
        self._start_ns = 0
        self._end_ns = 0
        self._channel_counts: Dict[int, int] = {}

    def _flush(self):
        data = self._builder.end()
        if data:
            self._stream.write(data)

    def start(self, profile: str = "", library: str = ""):
        self._stream.write(MCAP0_MAGIC)
        Header(profile, library).write(self._builder)
        self._flush()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        schema = self._schemas[schema_id] = Schema(id=schema_id, data=data, encoding=encoding,
                                                   name=name)
        schema.write(self._builder)
        self._flush()
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Dict[str, str] = None) -> int:
        channel_id = len(self._channels) + 1
        channel = self._channels[channel_id] = Channel(
            id=channel_id, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
            metadata=dict(metadata or {}))
        channel.write(self._builder)
        self._flush()
        return channel_id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0):
        record = _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id,
                               sequence, log_time, publish_time)
        self._stream.write(record + data)
        if self._message_count == 0 or log_time < self._start_ns:
            self._start_ns = log_time
        if log_time > self._end_ns:
            self._end_ns = log_time
        counts = self._channel_counts
        counts[channel_id] = counts.get(channel_id, 0) + 1
        self._message_count += 1

    def add_metadata(self, name: str, data: Dict[str, str]):
        offset = self._stream.tell()
        self._metadata_count += 1
        Metadata(name=name, metadata=data).write(self._builder)
        self._metadata_indexes.append(
            MetadataIndex(offset=offset, length=self._builder.count, name=name))
        self._flush()

    def flush(self):
        self._stream.flush()

    def finish(self):
        DataEnd(0).write(self._builder)
        self._flush()
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets: List[SummaryOffset] = []

        def group(opcode, records):
            start = summary.count
            for r in records:
                r.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=summary.count - start))

        stats = Statistics(
            message_count=self._message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0,
            metadata_count=self._metadata_count, chunk_count=0,
            message_start_time=self._start_ns, message_end_time=self._end_ns,
            channel_message_counts=dict(self._channel_counts))
        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, [])
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + summary.count
        for o in offsets:
            o.write(summary)
        data = summary.end()
        start_field = 0 if not data else summary_start
        crc = zlib.crc32(data)
        crc = zlib.crc32(_FOOTER_CRC_PREFIX.pack(Opcode.FOOTER, 8 + 8 + 4, start_field,
                                                 offset_start), crc)
        self._stream.write(data)
        Footer(summary_start=start_field, summary_offset_start=offset_start,
               summary_crc=crc).write(self._builder)
        self._flush()
        self._stream.write(MCAP0_MAGIC)
