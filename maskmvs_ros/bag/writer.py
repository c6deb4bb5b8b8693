"""Atomic, deterministic rosbag2 (mcap storage) writer.

:class:`BagWriter` wraps :class:`rosbags.rosbag2.Writer` (rosbag2 version 9,
storage ``mcap``, types from the ROS 2 Jazzy typestore). The bag is built in
a hidden sibling folder ``OUT.partial-XXXX/OUT`` and renamed to ``OUT`` only
when :meth:`BagWriter.close` commits, so a crash never leaves a half bag at
``OUT``. The mcap file inside is therefore always named ``OUT.mcap``. (Only
a killed process, SIGKILL or power loss, can leave an ``OUT.partial-XXXX``
folder behind; it is never mistaken for the bag.) A caller may name its own
partial folder (``partial_dir``, replay's ``OUT.partial``).

Durability: when an mcap chunk (about 1 MiB; the first one holds the schemas
and channels) is complete, the file is ended there with a summary-less
footer and fsynced; the next chunk overwrites that footer. A writer killed
between chunks leaves a valid mcap of every chunk so far (``mcap``'s
``make_reader`` reads it linearly); one killed while writing a chunk leaves
that chunk cut off, and a linear reader (``mcap``'s ``StreamReader``,
:func:`maskmvs_ros.bag.open_bag`) still reads every chunk before it.

Every topic records its offered QoS profiles (the ``offered_qos_profiles``
field of metadata.yaml and of the mcap channel metadata, in the Jazzy
``ros2 bag record`` form; presets in :mod:`maskmvs_ros.bag.qos`), so
``ros2 bag play`` can recreate publishers.

Determinism: rosbags writes no wall-clock time anywhere (not in
metadata.yaml, not in the mcap header, which holds the library name
``rosbags-<version>``), so the same messages written to a path with the same
final name give byte-identical ``metadata.yaml`` and ``.mcap`` files.
"""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.interfaces import Qos
from rosbags.rosbag2 import (
    CompressionFormat,
    CompressionMode,
    StoragePlugin,
    Writer,
    WriterError,
)
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from maskmvs_ros.bag.qos import BagQos, offered_qos
from maskmvs_ros.errors import BagError

__all__ = [
    "BagQos",
    "BagWriter",
    "INTERRUPTED_KEY",
    "offered_qos",
]

INTERRUPTED_KEY = "maskmvs.interrupted"
"""custom_data key set to ``"true"`` in a bag committed after Ctrl-C."""


# DataEnd (crc 0), Footer without summary (summary_start 0, crc 0), closing magic: the end of a
# summary-less mcap that every reader (``mcap.reader.make_reader`` included) reads linearly.
_MCAP_TRAILER = b"\x0f" + struct.pack("<QI", 4, 0) + b"\x02" + struct.pack("<QQQI", 20, 0, 0, 0) + b"\x89MCAP0\r\n"


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


class BagWriter:
    """Write a rosbag2 mcap bag atomically; use as a context manager.

    Leaving the ``with`` block normally commits the bag. An exception discards
    it (nothing is left at ``path``), except ``KeyboardInterrupt`` when
    ``keep_on_interrupt`` is true: then what was written so far is committed,
    marked ``custom_data[INTERRUPTED_KEY] = "true"``, and the interrupt
    propagates.

    Args:
        path: the bag directory to create.
        overwrite: replace an existing ``path`` (file or folder) on commit.
        typestore: rosbags typestore for serialisation (default ROS 2 Jazzy).
        keep_on_interrupt: commit on ``KeyboardInterrupt`` instead of discarding.
        compress: zstd-compress the mcap chunks (mcap-internal, so ``ros2 bag
            play`` and any mcap reader still read the file directly).
        partial_dir: an existing folder to build the bag in (as
            ``partial_dir/NAME``) instead of a new ``NAME.partial-XXXX``; it
            is removed, with everything in it, on commit or abort.

    Example::

        with BagWriter(out) as bag:
            bag.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
            bag.write("/camera/image_raw", stamp_ns, image_msg)
    """

    def __init__(
        self,
        path: str | Path,
        *,
        overwrite: bool = False,
        typestore: Any = None,
        keep_on_interrupt: bool = True,
        compress: bool = False,
        partial_dir: Path | None = None,
    ) -> None:
        self.path = Path(path)
        self._given_partial = partial_dir
        self._chunks_synced = 0
        self.compress = compress
        self.overwrite = overwrite
        self.keep_on_interrupt = keep_on_interrupt
        self.typestore = get_typestore(Stores.ROS2_JAZZY) if typestore is None else typestore
        self.counts: dict[str, int] = {}
        self._check_target()
        self._connections: dict[str, Any] = {}
        self._msgtypes: dict[str, str] = {}
        self._partial: Path | None = None
        self._writer: Writer | None = None

    def _check_target(self) -> None:
        if (self.path.exists() or self.path.is_symlink()) and not self.overwrite:
            raise BagError(f"output {str(self.path)!r} exists; pass overwrite=True (--overwrite)")

    def open(self) -> None:
        """Create the partial folder and start the rosbags writer."""
        if self._writer is not None:
            raise BagError(f"bag writer for {str(self.path)!r} is already open")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._partial = self._given_partial or Path(
                tempfile.mkdtemp(prefix=f"{self.path.name}.partial-", dir=self.path.parent)
            )
            writer = Writer(self._partial / self.path.name, version=9, storage_plugin=StoragePlugin.MCAP)
            if self.compress:
                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            writer.open()
        except (OSError, WriterError) as err:
            self._discard()
            raise BagError(f"cannot create bag {str(self.path)!r}: {err}") from err
        self._writer = writer

    def add_topic(self, topic: str, msgtype: str, qos: BagQos | Qos | Sequence[Qos] = BagQos.RELIABLE) -> None:
        """Declare a topic of ``msgtype`` (e.g. ``sensor_msgs/msg/Image``) with its offered QoS."""
        writer = self._require_open()
        if topic in self._connections:
            raise BagError(f"topic {topic!r} was already added to bag {str(self.path)!r}")
        if msgtype not in self.typestore.types:
            raise BagError(f"message type {msgtype!r} of topic {topic!r} is not in the typestore")
        if isinstance(qos, BagQos):
            profiles = [offered_qos(qos)]
        elif isinstance(qos, Qos):
            profiles = [qos]
        else:
            profiles = list(qos)
        try:
            connection = writer.add_connection(topic, msgtype, typestore=self.typestore, offered_qos_profiles=profiles)
        except WriterError as err:
            raise BagError(f"cannot add topic {topic!r} ({msgtype}): {err}") from err
        self._connections[topic] = connection
        self._msgtypes[topic] = msgtype
        self.counts[topic] = 0

    def write(self, topic: str, stamp_ns: int, msg: object) -> None:
        """Serialise ``msg`` (a rosbags dataclass) to CDR and write it at log time ``stamp_ns``."""
        writer = self._require_open()
        if topic not in self._connections:
            raise BagError(
                f"topic {topic!r} was not added to bag {str(self.path)!r}; added: {sorted(self._connections)}"
            )
        is_int = isinstance(stamp_ns, (int, np.integer)) and not isinstance(stamp_ns, bool)
        if not is_int or stamp_ns < 0:
            raise BagError(f"log time of a {topic!r} message must be int ns >= 0, got {stamp_ns!r}")
        stamp_ns = int(stamp_ns)
        msgtype = self._msgtypes[topic]
        try:
            data = self.typestore.serialize_cdr(msg, msgtype)
        except (SerdeError, AttributeError, TypeError, ValueError, KeyError, struct.error) as err:
            raise BagError(f"cannot serialise a {msgtype} message for {topic!r}: {err}") from err
        writer.write(self._connections[topic], stamp_ns, data)
        self.counts[topic] += 1
        self._sync_chunks(writer)

    def _sync_chunks(self, writer: Writer) -> None:
        """When rosbags has just closed a chunk: end the file there (see the module docstring), fsync."""
        storage: Any = writer.storage  # rosbags' McapWriter: .chunks (chunk indexes so far), .bio (the file)
        if len(storage.chunks) == self._chunks_synced:
            return
        self._chunks_synced = len(storage.chunks)
        bio = storage.bio
        end = bio.tell()
        bio.write(_MCAP_TRAILER)  # overwritten by the next chunk (or by close's summary, always longer)
        bio.flush()
        os.fsync(bio.fileno())
        bio.seek(end)

    def close(self, *, interrupted: bool = False) -> Path:
        """Finish the bag and move it to ``path``; returns ``path``."""
        writer = self._require_open()
        try:
            if interrupted:
                writer.set_custom_data(INTERRUPTED_KEY, "true")
            writer.close()
            self._writer = None
            self._commit()
        except BaseException:
            self.abort()
            raise
        return self.path

    def _commit(self) -> None:
        assert self._partial is not None
        built = self._partial / self.path.name
        try:
            if self.path.exists() or self.path.is_symlink():
                self._check_target()
                old = self.path.with_name(f"{self.path.name}.old-{self._partial.name[-8:]}")
                os.replace(self.path, old)
                os.replace(built, self.path)
                _remove(old)
            else:
                os.replace(built, self.path)
        except OSError as err:
            raise BagError(f"cannot move finished bag into {str(self.path)!r}: {err}") from err
        self._discard()

    def abort(self) -> None:
        """Drop everything written; nothing is left at ``path`` or next to it."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.abort()
        self._discard()

    def _discard(self) -> None:
        partial, self._partial = self._partial, None
        if partial is not None:
            shutil.rmtree(partial, ignore_errors=True)

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise BagError(f"bag writer for {str(self.path)!r} is not open (use a with block)")
        return self._writer

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._writer is None:
            return
        if exc_type is None:
            self.close()
        elif issubclass(exc_type, KeyboardInterrupt) and self.keep_on_interrupt:
            self.close(interrupted=True)
        else:
            self.abort()
