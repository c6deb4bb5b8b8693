"""Plain mcap files written outside ROS, read with the ``mcap`` library.

Such files (Foxglove tools, ``mcap.writer.Writer``) need not carry the
``ros2`` profile rosbags insists on. Their schemas (``ros2msg`` text or
``ros2idl``) are registered into an empty rosbags typestore with
:func:`rosbags.typesys.get_types_from_msg` / ``get_types_from_idl``, and CDR
message payloads are decoded with that typestore, so messages come out as
the same kind of rosbags dataclasses as from a rosbag2 bag. Schema names of
the form ``pkg/Type`` are read as ``pkg/msg/Type``. Chunks are read one by
one (:mod:`maskmvs_ros.bag.mcap_chunks`): an undecodable message or chunk is
recorded in ``bad_messages`` and skipped, and a file without a summary is
read up to its last complete record.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.records import Channel, Schema
from rosbags.serde import SerdeError
from rosbags.typesys import (
    Stores,
    TypesysError,
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
)

from maskmvs_ros.bag.mcap_chunks import ChunkedMcap
from maskmvs_ros.bag.source import BadBagMessage, BagMessage, BagSource
from maskmvs_ros.errors import BagError

__all__ = ["PlainMcapSource"]

_IDL_SEPARATOR = "=" * 80 + "\n"
_MCAP_ERRORS = (McapError, EOFError, OSError, struct.error, ValueError, KeyError, IndexError)


def _msgtype_name(schema_name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type``; other names unchanged."""
    parts = schema_name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else schema_name


def _types_of_schema(schema: Schema) -> dict[str, Any]:
    """Rosbags type definitions declared by one mcap schema record."""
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
        self.bad_messages = []
        try:
            self._stream: IO[bytes] = path.open("rb")
        except OSError as err:
            raise BagError(f"cannot open mcap file {str(path)!r}: {err.strerror}") from err
        try:
            self._mcap = ChunkedMcap(self._stream, str(path))
        except BagError:
            self._stream.close()
            raise
        schemas, channels, counts = self._mcap.schemas, self._mcap.channels, self._mcap.counts

        self._channels: dict[int, Channel] = dict(channels)
        self._schemas: dict[int, Schema] = dict(schemas)
        self.typestore = get_typestore(Stores.EMPTY)
        try:
            for known in self._schemas.values():
                self.typestore.register(_types_of_schema(known))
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
                    f"mcap file {str(path)!r}: topic {channel.topic!r} carries both {previous!r} and {msgtype!r}"
                )
            count = counts.get(channel_id, 0)
            self._counts[channel.topic] = self._counts.get(channel.topic, 0) + count

    def topics(self) -> dict[str, str]:
        """Topic name -> message type."""
        return dict(self._topics)

    def message_counts(self) -> dict[str, int]:
        """Topic name -> number of messages."""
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
        wanted = {cid for cid, channel in self._channels.items() if channel.topic in topics}
        reported = 0
        try:
            for channel, message in self._mcap.messages(wanted):
                reported = self._report_lost(reported)
                schema = self._schemas.get(channel.schema_id)
                msgtype = _msgtype_name(schema.name) if schema is not None else ""
                try:
                    msg = self.typestore.deserialize_cdr(message.data, msgtype)
                except (*_MCAP_ERRORS, SerdeError, TypeError, AssertionError) as err:
                    self.bad_messages.append(
                        BadBagMessage(
                            channel.topic,
                            int(message.log_time),
                            f"cannot decode {len(message.data)} bytes as {msgtype}: {type(err).__name__}: {err}",
                        )
                    )
                    continue
                yield BagMessage(channel.topic, msgtype, int(message.log_time), msg)
        finally:
            self._report_lost(reported)

    def _report_lost(self, reported: int) -> int:
        """Move chunks lost since the last call into ``bad_messages``; returns the new count."""
        for lost in self._mcap.lost[reported:]:
            self.bad_messages.append(
                BadBagMessage(
                    ",".join(lost.topics) or "*",
                    lost.start_ns,
                    f"chunk at byte {lost.offset} (log time {lost.start_ns}..{lost.end_ns} ns) is unreadable: "
                    f"{lost.reason}",
                )
            )
        return len(self._mcap.lost)

    def close(self) -> None:
        """Close the file."""
        self._stream.close()
