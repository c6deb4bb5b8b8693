"""The read side of a bag: :class:`BagSource`, shared by every storage backend.

A source lists its topics with their message types and yields decoded
messages (rosbags dataclasses) in log-time order. A message that cannot be
decoded (bad CDR, zero length, another type's bytes) and a chunk that cannot
be read are not errors: each is appended to :attr:`BagSource.bad_messages`
as a :class:`BadBagMessage` and reading goes on. Only a container that
cannot be read any further raises :class:`ReadStopped` (a
:class:`~maskmvs_ros.errors.BagError`), after every message before that point. Backends live in
:mod:`maskmvs_ros.bag.reader` (rosbag2 folders and files, via rosbags) and
:mod:`maskmvs_ros.bag.plain_mcap` (mcap files written outside ROS).
"""

from __future__ import annotations

import abc
from collections.abc import Collection, Iterable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

from maskmvs_ros.errors import BagError

__all__ = ["BagMessage", "BadBagMessage", "BagSource", "ReadStopped", "describe_topics"]


class BagMessage(NamedTuple):
    """One decoded message: topic, message type, log time (ns) and the rosbags dataclass."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


class ReadStopped(BagError):
    """The container cannot be read past this point; every message before it was yielded.

    Attributes:
        last_log_time_ns: log time of the last message read (None: none).
    """

    def __init__(self, message: str, last_log_time_ns: int | None = None) -> None:
        super().__init__(message)
        self.last_log_time_ns = last_log_time_ns


class BadBagMessage(NamedTuple):
    """A message (or a whole chunk, ``topic`` listing its topics) skipped while reading.

    ``log_time_ns`` is the message's log time (a chunk's first), ``reason`` says what was wrong.
    """

    topic: str
    log_time_ns: int
    reason: str


def describe_topics(topics: dict[str, str]) -> str:
    """``"/a (pkg/msg/A), /b (pkg/msg/B)"``, or ``"no topics"``, for error messages."""
    if not topics:
        return "no topics"
    return ", ".join(f"{name} ({msgtype})" for name, msgtype in sorted(topics.items()))


class BagSource(abc.ABC):
    """An open bag; close it (or use it as a context manager) when done.

    Attributes:
        path: the path the bag was opened from.
        typestore: the rosbags typestore the messages were decoded with.
        bad_messages: messages and chunks skipped so far, in reading order.
    """

    path: Path
    typestore: Any
    bad_messages: list[BadBagMessage]

    @abc.abstractmethod
    def topics(self) -> dict[str, str]:
        """Map of topic name to message type (``pkg/msg/Type``)."""

    @abc.abstractmethod
    def message_counts(self) -> dict[str, int]:
        """Number of messages per topic (as the bag's index states)."""

    @abc.abstractmethod
    def _iter(self, topics: list[str]) -> Iterator[BagMessage]:
        """Yield messages of ``topics`` in log-time order; backends translate their errors."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the file handles."""

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Decoded messages of ``topics`` (default: all) in log-time order.

        Yields :class:`BagMessage` tuples ``(topic, msgtype, log_time_ns, msg)``.
        Raises BagError, listing the bag's topics, when a requested topic is absent.
        """
        available = self.topics()
        wanted = sorted(available) if topics is None else list(dict.fromkeys(topics))
        for topic in wanted:
            if topic not in available:
                raise BagError(f"bag {str(self.path)!r} has no topic {topic!r}; it has: {describe_topics(available)}")
        return self._iter(wanted)

    def require_topic(self, topic: str, msgtype: str | Collection[str]) -> str:
        """Check that ``topic`` exists with one of the accepted types; return its type.

        Raises:
            BagError: the topic is absent (the message lists every topic and
                type of the bag) or has another type (expected vs actual).
        """
        available = self.topics()
        accepted = {msgtype} if isinstance(msgtype, str) else set(msgtype)
        if topic not in available:
            raise BagError(
                f"bag {str(self.path)!r} has no topic {topic!r} (expected type "
                f"{' or '.join(sorted(accepted))}); it has: {describe_topics(available)}"
            )
        actual = available[topic]
        if actual not in accepted:
            raise BagError(
                f"topic {topic!r} in bag {str(self.path)!r} has type {actual!r}, "
                f"expected {' or '.join(repr(t) for t in sorted(accepted))}"
            )
        return actual

    def __enter__(self) -> BagSource:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
