"""Open any bag the project reads: :func:`open_bag`.

Accepted inputs:

* a rosbag2 folder with ``metadata.yaml`` (sqlite3 or mcap storage),
* a single rosbag2 storage file, ``.db3`` or ``.mcap``,
* a plain ``.mcap`` written outside ROS (Foxglove tools, the ``mcap``
  library) with ros2msg / ros2idl schemas and CDR messages.

A rosbag2 folder whose storage is one ``.mcap`` file is read like a
standalone ``.mcap`` (chunk by chunk, see below). Other rosbag2 folders and
``.db3`` files are read by rosbags'
:class:`~rosbags.highlevel.AnyReader`, which builds its types from the
definitions stored in the bag (falling back to ROS 2 Jazzy types for old
bags that store none). A standalone ``.mcap`` file, whether rosbag2's own or
written elsewhere, goes to :class:`~maskmvs_ros.bag.plain_mcap.PlainMcapSource`
(the ``mcap`` library): rosbags refuses mcap files whose profile is not
``ros2`` or that mix in non-ROS schemas (e.g. ``jsonschema``), which tools
outside ROS write. Every failure of the lower layers surfaces as one
:class:`~maskmvs_ros.errors.BagError` naming the path.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterator
from pathlib import Path

import apsw
import yaml
from mcap.exceptions import McapError
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore

from maskmvs_ros.bag.plain_mcap import PlainMcapSource
from maskmvs_ros.bag.source import BadBagMessage, BagMessage, BagSource, ReadStopped
from maskmvs_ros.errors import BagError

__all__ = ["open_bag", "RosbagsSource", "MCAP_MAGIC", "SQLITE_MAGIC"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"

_LOW_LEVEL_ERRORS = (
    AnyReaderError,
    ReaderError,
    SerdeError,
    TypesysError,
    apsw.Error,
    sqlite3.Error,
    McapError,
    OSError,
    EOFError,
    struct.error,
    KeyError,
    ValueError,
    IndexError,
    AssertionError,  # rosbags asserts on some malformed records
)


def _corrupt(path: Path, err: BaseException) -> BagError:
    return BagError(f"bag {str(path)!r} is corrupt or truncated: {err}")


class RosbagsSource(BagSource):
    """A rosbag2 folder (sqlite3 or mcap storage) or a ``.db3`` file, read with rosbags."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.bad_messages = []
        self._reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        try:
            self._reader.open()
        except (FileNotFoundError, *_LOW_LEVEL_ERRORS) as err:
            raise _corrupt(path, err) from err
        self.typestore = self._reader.typestore
        infos = self._reader.topics
        mixed = [name for name, info in infos.items() if info.msgtype is None]
        if mixed:
            self._reader.close()
            raise BagError(f"bag {str(path)!r}: topics {mixed} carry more than one message type")
        self._topics = {name: str(info.msgtype) for name, info in infos.items()}
        self._counts = {name: int(info.msgcount) for name, info in infos.items()}

    def topics(self) -> dict[str, str]:
        """Topic name -> message type."""
        return dict(self._topics)

    def message_counts(self) -> dict[str, int]:
        """Topic name -> number of messages."""
        return dict(self._counts)

    def _iter(self, topics: list[str]) -> Iterator[BagMessage]:
        wanted = set(topics)
        connections = [c for c in self._reader.connections if c.topic in wanted]
        if not connections:
            return
        last: int | None = None
        try:
            for connection, log_time_ns, raw in self._reader.messages(connections=connections):
                try:
                    msg = self._reader.deserialize(raw, connection.msgtype)
                except (*_LOW_LEVEL_ERRORS, TypeError) as err:
                    self.bad_messages.append(
                        BadBagMessage(
                            connection.topic,
                            int(log_time_ns),
                            f"cannot decode {len(raw)} bytes as {connection.msgtype}: {type(err).__name__}: {err}",
                        )
                    )
                    continue
                last = int(log_time_ns)
                yield BagMessage(connection.topic, connection.msgtype, last, msg)
        except _LOW_LEVEL_ERRORS as err:
            raise ReadStopped(str(_corrupt(self.path, err)), last) from err

    def close(self) -> None:
        """Close the bag."""
        if self._reader.stack is not None:
            self._reader.close()


def _magic(path: Path) -> bytes:
    try:
        with path.open("rb") as stream:
            return stream.read(16)
    except OSError as err:
        raise BagError(f"cannot read bag file {str(path)!r}: {err.strerror}") from err


def _single_mcap(folder: Path) -> Path | None:
    """The one storage file of an mcap-storage rosbag2 folder, or None (then rosbags reads it)."""
    try:
        info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        files = [folder / name for name in info["relative_file_paths"]]
        mcap = info["storage_identifier"] == "mcap"
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None
    return files[0] if mcap and len(files) == 1 and files[0].is_file() else None


def open_bag(path: str | Path) -> BagSource:
    """Open a bag for reading (see module docstring for what is accepted).

    Use as ``with open_bag(p) as bag: ...``. Raises BagError for a missing
    path, something that is not a bag, and a corrupt or truncated file.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"bag path {str(path)!r} does not exist")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            inside = sorted(p.name for p in path.iterdir())[:8]
            raise BagError(
                f"{str(path)!r} is not a rosbag2 folder: it has no metadata.yaml "
                f"(contents: {inside}); if a recording was cut off, run `ros2 bag reindex` on it"
            )
        single = _single_mcap(path)
        return PlainMcapSource(single) if single is not None else RosbagsSource(path)
    magic = _magic(path)
    if magic.startswith(MCAP_MAGIC):
        return PlainMcapSource(path)
    if magic.startswith(SQLITE_MAGIC) and path.suffix == ".db3":
        return RosbagsSource(path)
    kind = "an empty file" if not magic else f"a file starting with {magic[:8]!r}"
    raise BagError(
        f"{str(path)!r} is not a bag: expected a rosbag2 folder, a .db3 (SQLite) or an .mcap file, got {kind}"
    )
