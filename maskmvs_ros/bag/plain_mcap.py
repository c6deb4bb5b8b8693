"""Plain mcap files written outside ROS, read with the ``mcap`` library.

Such files (Foxglove tools, ``mcap.writer.Writer``) need not carry the
``ros2`` profile rosbags insists on. Their schemas (``ros2msg`` text or
``ros2idl``) are registered into an empty rosbags typestore with
:func:`rosbags.typesys.get_types_from_msg` / ``get_types_from_idl``, and CDR
message payloads are decoded with that typestore, so messages come out as
the same kind of rosbags dataclasses as from a rosbag2 bag. Schema names of
the form ``pkg/Type`` are read as ``pkg/msg/Type``.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.serde import SerdeError
from rosbags.typesys import (
    Stores,
    TypesysError,
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
)

from maskmvs_ros.bag.source import BagMessage, BagSource
from maskmvs_ros.errors import BagError

__all__ = ["PlainMcapSource"]

_IDL_SEPARATOR = "=" * 80 + "\n"
_MCAP_ERRORS = (McapError, EOFError, OSError, struct.error, ValueError, KeyError, IndexError)


def _msgtype_name(schema_name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type``; other names unchanged."""
    parts = schema_name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else schema_name


def _types_of_schema(schema: Schema) -> dict[str, Any]:
    """rosbags type definitions declared by one mcap schema record."""
    text = schema.data.decode("utf-8")
    name = _msgtype_name(schema.name)
    if schema.encoding == "ros2msg":
        return dict(get_types_from_msg(text, name))
    if schema.encoding in ("ros2idl", "omgidl"):
        types: dict[str, Any] = {}
        sections = text.split(_IDL_SEPARATOR)[1:] if text.startswith(_IDL_SEPARATOR) else [text]
        for section in sections:
            idl = section.split("\n", 1)[1] if section.startswith("IDL: ") else section
            types.update(get_types_from_idl(idl))
        return types
    return {}


class PlainMcapSource(BagSource):
    """An mcap file of CDR messages with ROS 2 schemas, not necessarily ros2-profile."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._stream: IO[bytes] = path.open("rb")
        except OSError as err:
            raise BagError(f"cannot open mcap file {str(path)!r}: {err.strerror}") from err
        try:
            self._reader = make_reader(self._stream)
            summary = self._reader.get_summary()
            if summary is not None:
                schemas, channels = summary.schemas, summary.channels
                stats = summary.statistics
                counts = dict(stats.channel_message_counts) if stats is not None else None
            else:
                schemas, channels, counts = self._scan()
        except _MCAP_ERRORS as err:
            self._stream.close()
            raise BagError(f"mcap file {str(path)!r} is corrupt or truncated: {err}") from err

        self._channels: dict[int, Channel] = dict(channels)
        self._schemas: dict[int, Schema] = dict(schemas)
        self.typestore = get_typestore(Stores.EMPTY)
        try:
            for schema in self._schemas.values():
                self.typestore.register(_types_of_schema(schema))
        except (TypesysError, UnicodeDecodeError) as err:
            self._stream.close()
            raise BagError(f"mcap file {str(path)!r} holds an unparsable schema: {err}") from err

        self._topics: dict[str, str] = {}
        self._counts: dict[str, int] = {}
        for channel_id, channel in sorted(self._channels.items()):
            schema = self._schemas.get(channel.schema_id)
            msgtype = _msgtype_name(schema.name) if schema is not None else ""
            previous = self._topics.setdefault(channel.topic, msgtype)
            if previous != msgtype:
                self._stream.close()
                raise BagError(
                    f"mcap file {str(path)!r}: topic {channel.topic!r} carries both "
                    f"{previous!r} and {msgtype!r}"
                )
            count = counts.get(channel_id, 0) if counts is not None else 0
            self._counts[channel.topic] = self._counts.get(channel.topic, 0) + count

    def _scan(self) -> tuple[dict[int, Schema], dict[int, Channel], dict[int, int]]:
        """Schemas, channels and counts of an mcap without a summary section."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        counts: dict[int, int] = {}
        self._stream.seek(0)
        for record in StreamReader(self._stream).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
        self._stream.seek(0)
        return schemas, channels, counts

    def topics(self) -> dict[str, str]:
        return dict(self._topics)

    def message_counts(self) -> dict[str, int]:
        return dict(self._counts)

    def _check_decodable(self, topics: list[str]) -> None:
        for channel in self._channels.values():
            if channel.topic not in topics:
                continue
            schema = self._schemas.get(channel.schema_id)
            if channel.message_encoding != "cdr":
                raise BagError(
                    f"topic {channel.topic!r} in {str(self.path)!r} has message encoding "
                    f"{channel.message_encoding!r}; only 'cdr' is supported"
                )
            if schema is None or _msgtype_name(schema.name) not in self.typestore.types:
                encoding = schema.encoding if schema is not None else "none"
                raise BagError(
                    f"topic {channel.topic!r} in {str(self.path)!r} has no usable ROS 2 schema "
                    f"(schema encoding {encoding!r}; expected 'ros2msg' or 'ros2idl')"
                )

    def _iter(self, topics: list[str]) -> Iterator[BagMessage]:
        if not topics:
            return
        self._check_decodable(topics)
        try:
            for schema, channel, message in self._reader.iter_messages(
                topics=topics, log_time_order=True
            ):
                msgtype = _msgtype_name(schema.name) if schema is not None else ""
                msg = self.typestore.deserialize_cdr(message.data, msgtype)
                yield BagMessage(channel.topic, msgtype, int(message.log_time), msg)
        except (*_MCAP_ERRORS, SerdeError) as err:
            raise BagError(f"mcap file {str(self.path)!r} is corrupt or truncated: {err}") from err

    def close(self) -> None:
        self._stream.close()
