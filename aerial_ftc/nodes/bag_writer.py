"""The recorder's writer process: serialized messages in on stdin, a rosbag2 bag out, via
rosbags.

The recorder node takes messages from its subscriptions and hands them here in batches, so
the bag's writing (record framing, the index, zstd chunk compression) runs on another core
than the lockstep loop (docs/recording.md). The bytes are written unchanged.

Protocol: frames of ``<B I`` (op, payload length) and the payload.

- ``OPEN``: JSON ``{"path", "storage": "mcap"|"sqlite3", "compress": bool}``
- ``TOPIC``: JSON ``{"id", "topic", "type", "qos": [[history, depth, reliability,
  durability, deadline_ns, lifespan_ns, liveliness, lease_ns, avoid], ...]}``
- ``DATA``: records of ``<H Q I`` (topic id, timestamp ns, length) and the message bytes
- ``FLUSH``: the open chunk goes to the file (a crash keeps everything up to here)
- ``CLOSE``: index and metadata.yaml; answers ``closed <count>`` on stdout

With ``AERIAL_FTC_BAG_WRITER_LOG`` set, every flush prints ``bag_writer: flushed <count>`` to
stderr (the messages in the file so far).

If stdin ends without CLOSE (the recorder was killed), the bag is closed all the same, with
everything that arrived. SIGINT is ignored: a terminal's Ctrl-C, sent to the whole process group,
must not close the bag before the recorder has handed over what it holds.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import sys
from typing import BinaryIO

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

OPEN, TOPIC, DATA, FLUSH, CLOSE = 1, 2, 3, 4, 5
FRAME = struct.Struct("<BI")
RECORD = struct.Struct("<HQI")


def frame(op: int, payload: bytes = b"") -> bytes:
    return FRAME.pack(op, len(payload)) + payload


def _qos(row):
    def duration(ns):
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)
    history, depth, reliability, durability, deadline, lifespan, liveliness, lease, avoid = row
    return Qos(QosHistory(history), depth, QosReliability(reliability), QosDurability(durability),
               duration(deadline), duration(lifespan), QosLiveliness(liveliness), duration(lease),
               bool(avoid))


class BagFile:
    """A rosbags Writer with the flush the recorder needs."""

    def __init__(self, path: str, storage: str, compress: bool) -> None:
        self.typestore = get_typestore(Stores.ROS2_KILTED)
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin[storage.upper()])
        if compress and storage == "mcap":          # zstd chunks, as ros2 bag's MCAP writes them
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.writer.open()
        self.storage = storage
        self.connections: dict[int, object] = {}
        self.count = 0

    def topic(self, spec: dict) -> None:
        self.connections[spec["id"]] = self.writer.add_connection(
            spec["topic"], spec["type"], typestore=self.typestore,
            offered_qos_profiles=[_qos(row) for row in spec["qos"]])

    def data(self, payload: memoryview) -> None:
        write, connections = self.writer.write, self.connections
        offset, end = 0, len(payload)
        while offset < end:
            cid, ns, n = RECORD.unpack_from(payload, offset)
            offset += RECORD.size
            write(connections[cid], ns, bytes(payload[offset:offset + n]))
            offset += n
            self.count += 1

    def flush(self) -> None:
        """Close the open chunk into the file and flush it (rosbags writes a chunk only when
        it reaches 1 MiB, and the index and footer only at close)."""
        storage = self.writer.storage
        if self.storage == "mcap":
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        else:
            storage.conn.commit()
        if os.environ.get("AERIAL_FTC_BAG_WRITER_LOG"):       # for tests and debugging
            print(f"bag_writer: flushed {self.count}", file=sys.stderr, flush=True)

    def close(self) -> None:
        self.writer.close()


def _read(stream, n: int) -> bytes | None:
    data = stream.read(n)
    return data if len(data) == n else None


def serve(stdin: BinaryIO, stdout: BinaryIO) -> int:
    bag = None
    while True:
        head = _read(stdin, FRAME.size)
        if head is None:                      # the recorder is gone: keep what arrived
            if bag is not None:
                bag.close()
                print(f"bag_writer: input ended without close; the bag holds {bag.count} messages",
                      file=sys.stderr)
            return 0
        op, n = FRAME.unpack(head)
        payload = _read(stdin, n) if n else b""
        if payload is None:
            continue                          # a frame cut short: the next read ends the loop
        if op == OPEN:
            spec = json.loads(payload)
            bag = BagFile(spec["path"], spec["storage"], spec.get("compress", True))
        elif op == TOPIC:
            bag.topic(json.loads(payload))
        elif op == DATA:
            bag.data(memoryview(payload))
        elif op == FLUSH:
            bag.flush()
        elif op == CLOSE:
            bag.close()
            stdout.write(f"closed {bag.count}\n".encode())
            stdout.flush()
            return 0


if __name__ == "__main__":
    # a terminal's Ctrl-C reaches the whole process group: the recorder decides when the bag
    # closes (and if it is gone, the end of stdin closes it), never the signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(serve(sys.stdin.buffer, sys.stdout.buffer))
