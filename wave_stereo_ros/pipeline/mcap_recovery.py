"""Read what a cut-off MCAP recording still holds: every complete message before the cut.

A recorder killed by a power loss leaves an MCAP file without its summary and footer (and
often without metadata.yaml), its last chunk cut in the middle. rosbags needs the summary
and refuses such a file. The MCAP project's stream reader reads the records in file order
instead; where it meets the cut, the complete records of the cut chunk are read as well
(uncompressed chunks only: a cut zstd or lz4 chunk cannot be decoded). The reader offers
the part of rosbags' Reader that this package uses: ``path``, ``connections``,
``messages(connections)`` and ``close()``.
"""

import io
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.metadata import parse_qos

_READ_ERRORS = (McapError, struct.error, ValueError, UnicodeDecodeError)
"""What reading a cut or damaged record raises (EndOfFile is an McapError)."""
_DEFINITION_FORMATS = {"ros2msg": MessageDefinitionFormat.MSG,
                       "ros2idl": MessageDefinitionFormat.IDL}


@dataclass(frozen=True)
class Cut:
    """One file of a recording that ends early, and what was read of it."""

    file: Path
    size: int
    messages: int
    last_log_time: Optional[int]
    data_complete: bool
    """True when only the index after the messages is missing (nothing was lost)."""
    lost_chunk: str = ""
    """Why the records of the cut chunk could not be read, if they could not."""

    def describe(self) -> str:
        """One sentence: the file, where it was cut, and how much was recovered."""
        if self.data_complete:
            return (f"{self.file.name} ends after its last message ({self.size} bytes, its "
                    f"index missing): all {self.messages} messages read")
        last = ("" if self.last_log_time is None
                else f", the last logged at {self.last_log_time / 1e9:.3f} s")
        lost = f"; {self.lost_chunk}" if self.lost_chunk else ""
        return (f"{self.file.name} is cut off mid-write after {self.size} bytes (no summary "
                f"or footer): {self.messages} complete messages recovered{last}{lost}")


def _cut_chunk_records(stream: ReadDataStream) -> Tuple[List, str]:
    """Return the whole records of a chunk cut short, read from its opcode onwards."""
    try:
        if stream.read1() != Opcode.CHUNK:
            return [], ""
        stream.read8()
        chunk = Chunk.read(stream)  # its data ends where the file does
    except _READ_ERRORS:
        return [], ""
    if chunk.compression:
        return [], f"the cut chunk is {chunk.compression}-compressed and cannot be decoded"
    records = []
    try:
        for record in StreamReader(io.BytesIO(chunk.data), skip_magic=True).records:
            records.append(record)
    except _READ_ERRORS:
        pass  # the record the cut falls in
    return records, ""


def file_records(path: Path, on_cut: Callable[[Cut], None]) -> Iterator:
    """Yield the Schema, Channel and Message records of one MCAP file in file order.

    A file that ends early is reported to ``on_cut`` once its readable records are out.
    """
    messages, last_log_time, data_complete = 0, None, False
    readable = 0
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream, emit_chunks=True, validate_crcs=True).records:
                inner = breakup_chunk(record, validate_crc=True) if isinstance(
                    record, Chunk) else [record]
                for item in inner:
                    if isinstance(item, Message):
                        messages += 1
                        last_log_time = item.log_time
                    yield item
                data_complete |= isinstance(record, DataEnd)
                if isinstance(record, Footer):
                    return
                readable = stream.tell()
        except _READ_ERRORS:
            pass
        stream.seek(readable)
        lost_chunk = ""
        if not data_complete:
            records, lost_chunk = _cut_chunk_records(ReadDataStream(stream))
            for item in records:
                if isinstance(item, Message):
                    messages += 1
                    last_log_time = item.log_time
                yield item
    on_cut(Cut(path, path.stat().st_size, messages, last_log_time, data_complete, lost_chunk))


def _recording_files(path: Path) -> Tuple[List[Path], Dict[str, str]]:
    """Return a recording's MCAP files in order and its type hashes by topic, if recorded."""
    if path.is_file():
        return [path], {}
    metadata, hashes = path / "metadata.yaml", {}
    files = sorted(path.glob("*.mcap"))
    try:
        info = yaml.safe_load(metadata.read_text())["rosbag2_bagfile_information"]
        listed = [path / Path(name).name for name in info["relative_file_paths"]]
        files = [file for file in listed if file.is_file()] or files
        hashes = {entry["topic_metadata"]["name"]:
                  entry["topic_metadata"].get("type_description_hash", "")
                  for entry in info.get("topics_with_message_count") or ()}
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        pass  # a killed recorder writes no metadata.yaml: the MCAP files say enough
    return files, hashes


class RecoveredMcapReader:
    """Reads the complete messages of an MCAP recording whose end is missing."""

    def __init__(self, path):
        self.path = Path(path)
        self.files, self._hashes = _recording_files(self.path)
        self.cuts: List[Cut] = []
        self._by_key: Dict[tuple, Connection] = {}
        counts: Dict[tuple, int] = {}
        for file in self.files:  # one pass to count, as rosbags' summary would tell
            for key, _, _ in self._messages_of(file, self.cuts.append):
                counts[key] = counts.get(key, 0) + 1
        self._by_key = {key: connection._replace(msgcount=counts.get(key, 0))
                        for key, connection in self._by_key.items()}
        self.connections: List[Connection] = list(self._by_key.values())

    def _messages_of(self, file: Path, on_cut) -> Iterator:
        """Yield (connection key, log time, data) of one file; register new connections."""
        schemas: Dict[int, Schema] = {}
        channels: Dict[int, tuple] = {}
        for record in file_records(file, on_cut):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = self._register(record, schemas.get(record.schema_id))
            elif isinstance(record, Message) and record.channel_id in channels:
                yield channels[record.channel_id], record.log_time, record.data

    def _register(self, channel: Channel, schema: Optional[Schema]) -> tuple:
        """Return the key of the channel's connection, creating it on first sight."""
        typename = schema.name if schema else ""
        key = (channel.topic, typename, channel.message_encoding)
        if key not in self._by_key:
            definition = MessageDefinition(
                _DEFINITION_FORMATS.get(schema.encoding, MessageDefinitionFormat.NONE)
                if schema else MessageDefinitionFormat.NONE,
                schema.data.decode(errors="replace") if schema else "")
            try:
                qos = parse_qos(channel.metadata.get("offered_qos_profiles", ""))
            except ReaderError:
                qos = []
            self._by_key[key] = Connection(
                len(self._by_key) + 1, channel.topic, typename, definition,
                self._hashes.get(channel.topic, ""), 0,
                ConnectionExtRosbag2(channel.message_encoding, qos), self)
        return key

    def messages(self, connections: Sequence[Connection] = ()
                 ) -> Iterator[Tuple[Connection, int, bytes]]:
        """Yield (connection, log time ns, raw CDR) of the wanted connections, in file order."""
        wanted = {c.id for c in connections} or {c.id for c in self.connections}
        for file in self.files:
            for key, log_time, data in self._messages_of(file, lambda cut: None):
                connection = self._by_key[key]
                if connection.id in wanted:
                    yield connection, log_time, data

    def truncation(self) -> Optional[str]:
        """Describe where the recording was cut, or None if every file ended properly."""
        if not self.cuts:
            return None
        return "; ".join(cut.describe() for cut in self.cuts)

    def close(self) -> None:
        """Nothing stays open between reads; present for rosbags' Reader interface."""
