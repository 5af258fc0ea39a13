"""rosbag2 reading and writing (sqlite3 and mcap) with errors that say what is wrong.

Bags are written as rosbag2 version 9 (ROS 2 Jazzy's format) and every connection carries its
message definition and RIHS01 type hash, which real ``ros2 bag info/play`` need. The writer
is closed on every exit path — error or Ctrl-C included — so a partial bag is still valid.
An MCAP recording cut off mid-write (a recorder killed by a power loss) is read up to the
cut by :mod:`.mcap_recovery`; the tools then exit with :data:`TRUNCATED_INPUT_STATUS`.
"""

import sqlite3
from pathlib import Path
from typing import Dict, Iterable, Iterator, Optional, Sequence, Tuple

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from . import typestore
from .mcap_recovery import RecoveredMcapReader

BAG_VERSION = 9
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
DEFAULT_STORAGE = "mcap"
TRUNCATED_INPUT_STATUS = 3
"""Exit status of replay_bag and play_bag when the input was cut off: what it held was used."""


class BagError(RuntimeError):
    """A bag is missing, corrupt, or lacks a topic; the message names the bag and the fix."""


def open_reader(path):
    """Open a rosbag2 folder (or a single .mcap/.db3 file) for reading.

    Returns rosbags' Reader, or a RecoveredMcapReader for an MCAP recording that rosbags
    cannot open because its end is missing (:func:`truncation` then says where it ends).
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag (expected a rosbag2 folder with metadata.yaml).")
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, sqlite3.DatabaseError, SerdeError, ValueError, KeyError,
            OSError) as error:
        recovered = _recover_mcap(path)
        if recovered is not None:
            return recovered
        raise BagError(f"{path}: cannot open as a rosbag2 bag ({error}); it is corrupt or "
                       "not a bag — check it with `ros2 bag info` (a recording that was killed "
                       "may need `ros2 bag reindex`).") from None
    return reader


def _recover_mcap(path: Path) -> Optional[RecoveredMcapReader]:
    """Read an MCAP recording without its summary; None if that finds no message at all."""
    if path.suffix != ".mcap" and not any(path.glob("*.mcap")):
        return None
    try:
        recovered = RecoveredMcapReader(path)
    except OSError:
        return None
    if not any(connection.msgcount for connection in recovered.connections):
        return None
    return recovered


def truncation(reader) -> Optional[str]:
    """Say where a recovered recording was cut off; None for a bag that ended properly."""
    return reader.truncation() if isinstance(reader, RecoveredMcapReader) else None


def read_messages(reader: Reader, connections: Sequence[Connection]
                  ) -> Iterator[Tuple[Connection, int, bytes]]:
    """Yield (connection, log time ns, raw CDR) in log-time order, naming corruption clearly."""
    try:
        for connection, timestamp, raw in reader.messages(connections=connections):
            yield connection, timestamp, raw
    except (ReaderError, sqlite3.DatabaseError, SerdeError, ValueError, KeyError, OSError,
            EOFError) as error:
        raise BagError(f"{reader.path}: bag is corrupt or truncated while reading ({error}).") \
            from None


def image_topic(names: Iterable[str], topic: str) -> str:
    """Return ``topic``, or ``topic/compressed`` if only that one is among ``names``."""
    names = set(names)
    compressed = f"{topic}/compressed"
    return compressed if topic not in names and compressed in names else topic


def topic_connections(reader: Reader, topic: str, typenames: Iterable[str]) -> list:
    """Return the connections of ``topic``, refusing a missing topic or an unexpected type."""
    typenames = tuple(typenames)
    found = [c for c in reader.connections if c.topic == topic]
    if not found:
        available = ", ".join(sorted(f"{c.topic} ({c.msgtype})" for c in reader.connections))
        raise BagError(f"{reader.path}: topic {topic} is not in the bag; it has: "
                       f"{available or 'no topics'}. Pass the right name with its --*-topic "
                       "option.")
    wrong = [c.msgtype for c in found if c.msgtype not in typenames]
    if wrong:
        raise BagError(f"{reader.path}: topic {topic} has type {wrong[0]}, expected "
                       f"{' or '.join(typenames)}.")
    return found


def decode_recorded(raw, typename: str, topic: str):
    """Decode one CDR message, turning a malformed payload into a BagError."""
    try:
        return typestore.deserialize(raw, typename)
    except (SerdeError, ValueError, IndexError, KeyError) as error:
        raise BagError(f"message on {topic} does not decode as {typename} ({error}); "
                       "the bag is corrupt.") from None


class BagWriter:
    """A rosbag2 writer that registers topics on first use and always closes cleanly."""

    def __init__(self, path, storage: str = DEFAULT_STORAGE):
        """Create a new bag folder at ``path`` (which must not exist yet)."""
        if storage not in STORAGES:
            raise BagError(f"unknown storage {storage!r}; choose one of {', '.join(STORAGES)}.")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already; remove it or choose another output.")
        try:
            self._writer = Writer(self.path, version=BAG_VERSION,
                                  storage_plugin=STORAGES[storage])
            self._writer.open()
        except (WriterError, OSError) as error:
            raise BagError(f"cannot create bag {self.path}: {error}") from None
        self._connections: Dict[str, Connection] = {}
        self.counts: Dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, typename: str, qos=(), msgdef=None, digest=None) -> None:
        """Register ``topic`` once; types our typestore knows get their definition from it."""
        if topic in self._connections:
            return
        if not (msgdef and digest):
            msgdef = digest = None
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, typename, typestore=typestore.typestore(), msgdef=msgdef, rihs01=digest,
                offered_qos_profiles=list(qos))
        except (TypesysError, KeyError, WriterError) as error:
            raise BagError(
                f"cannot write topic {topic}: message type {typename} is unknown here and the "
                f"input bag gives no type hash for it ({error}); re-record it with ROS 2 Jazzy "
                "or leave the inputs out with --no-copy-inputs.") from None
        self.counts[topic] = 0

    def copy_topic(self, connection: Connection) -> None:
        """Register an input connection with its own definition, hash and QoS."""
        self.add_topic(connection.topic, connection.msgtype,
                       getattr(connection.ext, "offered_qos_profiles", ()),
                       connection.msgdef.data if connection.msgdef else None, connection.digest)

    def write_raw(self, topic: str, timestamp_ns: int, raw) -> None:
        """Write already-serialised CDR on a registered topic."""
        self._writer.write(self._connections[topic], int(timestamp_ns), raw)
        self.counts[topic] += 1

    def write(self, topic: str, timestamp_ns: int, message) -> None:
        """Serialise a rosbags message and write it, registering its topic if new."""
        self.add_topic(topic, message.__msgtype__)
        self.write_raw(topic, timestamp_ns, typestore.serialized_view(message))

    def close(self) -> None:
        """Write the index and metadata.yaml; safe to call more than once.

        Where that fails too (a disk still full), the bag keeps the chunks already on disk,
        and open_reader reads them as a recording cut off mid-write.
        """
        if not self.closed:
            self.closed = True
            try:
                self._writer.close()
            except (OSError, WriterError) as error:
                raise BagError(
                    f"cannot finish bag {self.path} ({getattr(error, 'strerror', None) or error})"
                    f": it lacks its index and metadata.yaml, but replay_bag, play_bag and "
                    f"evaluate read every complete message in it; free space and rerun for a "
                    f"whole bag.") from None

    def __enter__(self) -> "BagWriter":
        """Use as a context manager that closes (never aborts) the bag."""
        return self

    def __exit__(self, *exc_info) -> None:
        """Close the bag whether the block finished, failed or was interrupted."""
        self.close()
