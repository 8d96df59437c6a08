"""``aerial-ftc report BAG``: a run rebuilt from a rosbag2 bag alone.

The bag may be MCAP or sqlite3, written by the recorder or by ``ros2 bag record``, and closed
cleanly or cut short by a crash: an MCAP file without its index is read record by record, up
to where it ends. The scenario comes from the bag's ``scenario`` topic, which the plant
simulator publishes latched, unless ``--scenario`` names one. The run's outcome (status, steps,
wall time) comes from the plant's last report on ``/diagnostics``. A flight's bag (no
``ground_truth/state``: the mocap bridge's ``state`` and the controller's lifts) is reported
on the bridge's state, from its first stamp (docs/hardware.md). Every series is decoded
from the bytes with the codecs the nodes use (``nodes/cdr.py``) and goes through
:func:`aerial_ftc.runs.run_result`, as the launcher's does, so the metrics equal the run's to
the last digit.
"""

from __future__ import annotations

import struct
from collections import defaultdict
from io import BytesIO
from pathlib import Path

import yaml
import zstandard
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader, ReaderError
from std_msgs.msg import String

from .core.config import ConfigError
from .core.loop import Status
from .core.scenario import Scenario, load_scenario, parse_scenario
from .core.simulate import RunResult
from .nodes import cdr
from .nodes.convert import seconds, stamp_pair
from .runs import REQUIRED, SERIES, BagError, held_start, run_result

PLANT_STATUS = "plant_simulator: simulation"


def read_run(path: Path, scenario_file: Path | None = None) -> RunResult:
    """The run recorded in the bag at ``path`` (a bag directory, or its .mcap / .db3 file)."""

    topics, messages = _read(Path(path))
    wanted = {topic: name for name, (topic, _, _) in SERIES.items()}
    found = _match(topics, [*wanted, "scenario", "diagnostics"])
    # a flight: the bridge's state and the controller's lifts, no simulator
    flight = "ground_truth/state" not in found and "state" in found and "rotor_lifts" in found
    needed = ("measured", "command") if flight else REQUIRED
    missing = [SERIES[name][0] for name in needed if SERIES[name][0] not in found]
    if missing:
        raise BagError(f"{path}: no messages on {', '.join(missing)}, needed to rebuild the run "
                       f"(the bag has {', '.join(sorted(topics)) or 'no topics'}); record the "
                       "topics of docs/ros.md, Topics (aerial-ftc sim records them all)")
    scenario = _scenario(path, found, messages, scenario_file)
    series, counts = {}, {}
    for topic, name in wanted.items():
        if topic not in found:
            continue
        decode = _decoder(SERIES[name][1], cdr)
        try:
            series[name] = [decode(data) for data in messages[found[topic]]]
        except cdr.Malformed as exc:
            raise BagError(f"{path}: a malformed message on {found[topic]}: {exc}") from None
        counts[name] = len(series[name])
    if flight:
        return _flight(scenario, series, counts, found, messages)
    status, steps, wall, reason, mode = _outcome(found, messages, series, scenario)
    if mode == "realtime":          # the controller's messages come at their own rate: held
        return run_result(scenario, series, steps, status, wall, reason, counts,
                          backend="ros-realtime", hold=held_start(scenario))
    _check_complete(path, series, steps, scenario.dt)
    return run_result(scenario, series, steps, status, wall, reason, counts)


def _flight(scenario, series, counts, found, messages) -> RunResult:
    """A flight's run (docs/hardware.md): the bridge's state is the best there is of the
    truth; time counts from the first state (wall-clock stamps); every series holds its
    value until the next message, as the vehicle holds its inputs; no injected fault is
    known (rho = 0). Status failsafe if the controller's failsafe engaged."""
    t0 = min(s + 1e-9 * ns for (s, ns), _ in series["measured"])

    series = {k: [(stamp_pair(seconds(stamp) - t0), values) for stamp, values in v]
              for k, v in series.items()}
    series["state"] = series["measured"]
    counts = {**counts, "state": counts["measured"]}
    last = max(s + 1e-9 * ns for (s, ns), _ in series["measured"])
    steps = int(round(last / scenario.dt)) + 1
    status, reason = Status.OK, "a flight: metrics of the mocap bridge's state (no ground truth)"
    failsafe = _failsafe(found, messages)
    if failsafe is not None:
        status, reason = Status.FAILSAFE, f"the controller's failsafe engaged: {failsafe}"
    hold = {**held_start(scenario), "state": [float("nan")] * 12}
    return run_result(scenario, series, steps, status, None, reason, counts, backend="flight",
                      hold=hold)


#: the KeyValue key of the controller's failsafe reports on /diagnostics (docs/ros.md)
FAILSAFE_KEY = "failsafe"


def _failsafe(found, messages) -> str | None:
    """The first failsafe report of the controller on /diagnostics, if any."""
    if "diagnostics" not in found:
        return None
    for data in messages[found["diagnostics"]]:
        for st in deserialize_message(data, DiagnosticArray).status:
            # by key: the controller's failsafe reports carry ``failsafe`` (stale, geofence)
            if st.level == DiagnosticStatus.ERROR and any(kv.key == FAILSAFE_KEY
                                                          for kv in st.values):
                return st.message
            # bags recorded before the key existed: the message of the controller's report
            if (st.level == DiagnosticStatus.ERROR and "failsafe" in st.message
                    and "controller" in st.name and not st.values):
                return st.message
    return None


def _check_complete(path, series, steps: int, dt: float):
    """Every step of the run on every series the metrics use, or an error saying which are
    missing (a recorder started late, or a lossy QoS)."""
    for name in (*REQUIRED, "rho_hat"):
        if name not in series:
            continue
        seen = {round((s + 1e-9 * ns) / dt) for (s, ns), _ in series[name]}
        missing = [k for k in range(steps) if k not in seen]
        if missing:
            raise BagError(f"{path}: {SERIES[name][0]} misses {len(missing)} of the run's {steps} "
                           f"steps (the first at t = {missing[0] * dt:.3f} s): the recording did "
                           "not hold the whole run; metrics need every step (docs/recording.md)")


def _decoder(numbers: int, cdr):
    if numbers == 13:
        def odometry(data):
            stamp, pose, twist = cdr.odometry(data)
            return stamp, pose + twist
        return odometry
    if numbers == 4:
        return cdr.efforts
    return lambda data: cdr.vector(data, numbers)


# --- reading ---------------------------------------------------------------------------------

def _read(path: Path) -> tuple[dict[str, str], dict[str, list[bytes]]]:
    """(topic -> type, topic -> serialized messages in bag order) of every topic."""
    if not path.exists():
        raise BagError(f"{path}: no such bag (give a bag directory with metadata.yaml, or its "
                       ".mcap or .db3 file)")
    files = [path] if path.is_file() else sorted(path.glob("*.mcap"),
                                                 key=lambda f: (len(f.name), f.name))
    # an MCAP bag cut short has no footer, whether metadata.yaml was written or not: rosbags
    # needs the footer, the record reader does not
    if path.is_dir() and (path / "metadata.yaml").exists() and not any(map(_cut, files)):
        return _read_rosbags(path)
    if not files:
        raise BagError(f"{path}: holds no bag (no metadata.yaml and no .mcap file)")
    if files[0].suffix != ".mcap":
        raise BagError(f"{path}: a {files[0].suffix or 'plain'} file without the bag's "
                       "metadata.yaml; give the bag directory")
    types, messages = {}, defaultdict(list)
    for file in files:
        _read_mcap(file, types, messages)
    if not any(messages.values()):
        raise BagError(f"{path}: no messages: the file holds no complete message (cut before "
                       "its first chunk ends, or nothing was recorded)")
    return types, messages


def _read_rosbags(path: Path):
    types, messages = {}, defaultdict(list)
    try:
        with Reader(path) as reader:
            for c in reader.connections:
                types[c.topic] = c.msgtype
            for connection, _, data in reader.messages():
                messages[connection.topic].append(bytes(data))
    except ReaderError as exc:
        raise BagError(f"{path}: not a readable rosbag2 bag: {exc}") from None
    except Exception as exc:              # a storage file cut short or corrupt
        raise BagError(f"{path}: the bag is truncated or corrupt ({type(exc).__name__}: {exc}); "
                       f"read {sum(map(len, messages.values()))} messages before it") from None
    if not any(messages.values()):
        raise BagError(f"{path}: the bag holds no messages")
    return types, messages


MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD = struct.Struct("<BQ")          # an MCAP record's opcode and the length of its body
_FOOTER = _RECORD.size + 20             # the footer record: two offsets and a CRC
_READ = {Opcode.CHUNK: lambda stream, _: breakup_chunk(Chunk.read(stream), validate_crc=True),
         Opcode.MESSAGE: lambda stream, length: [Message.read(stream, length)],
         Opcode.SCHEMA: lambda stream, _: [Schema.read(stream)],
         Opcode.CHANNEL: lambda stream, _: [Channel.read(stream)]}


def _cut(file: Path) -> bool:
    """Whether an MCAP file lacks its footer and closing magic (a writer killed before it
    closed the file, or a copy cut short)."""
    tail = len(MCAP_MAGIC) + _FOOTER
    with file.open("rb") as f:
        f.seek(max(0, file.stat().st_size - tail))
        end = f.read()
    return file.stat().st_size < len(MCAP_MAGIC) + tail or not (
        end[0] == Opcode.FOOTER and end.endswith(MCAP_MAGIC))


def _read_mcap(file: Path, types: dict, messages: dict) -> None:
    """Every complete message of an MCAP file, into ``types`` and ``messages``: the file is
    read as a stream of records, up to its footer or to the first record it does not hold
    whole (a file cut short: the writer killed, a copy interrupted). A chunk counts whole or
    not at all: its compressed bytes decode only whole, and its CRC is checked."""
    if file.stat().st_size == 0:
        raise BagError(f"{file}: the file is empty")
    schemas, channels = {}, {}
    with file.open("rb") as f:
        if not MCAP_MAGIC.startswith(f.read(len(MCAP_MAGIC))):
            raise BagError(f"{file}: not a readable MCAP bag (it does not start with the MCAP "
                           "magic bytes)")
        while len(head := f.read(_RECORD.size)) == _RECORD.size:
            opcode, length = _RECORD.unpack(head)
            body = f.read(length)
            if opcode == Opcode.FOOTER or len(body) < length:
                return
            if opcode not in _READ:                 # indexes, statistics: the report needs none
                continue
            try:
                records = _READ[opcode](ReadDataStream(BytesIO(body)), length)
            except (McapError, ValueError, struct.error, zstandard.ZstdError):
                return                              # a damaged record ends the file as a cut does
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                    types[record.topic] = schemas.get(record.schema_id, "")
                elif record.channel_id in channels:
                    messages[channels[record.channel_id]].append(record.data)


def _match(topics, names) -> dict[str, str]:
    """name (relative) -> the bag's topic: ``/name``, else the one topic ending in ``/name``."""
    found = {}
    for name in names:
        if f"/{name}" in topics:
            found[name] = f"/{name}"
            continue
        candidates = sorted(t for t in topics if t.endswith(f"/{name}"))
        if len(candidates) == 1:
            found[name] = candidates[0]
        elif candidates:
            raise BagError(f"several vehicles' {name} in the bag ({', '.join(candidates)}); "
                           "report on one namespace at a time")
    return found


def _scenario(path, found, messages, scenario_file) -> Scenario:
    if scenario_file is not None:
        return load_scenario(scenario_file)
    if "scenario" not in found:
        raise BagError(f"{path}: no scenario topic in the bag (the plant simulator, and the "
                       "controller with publish_scenario, publish it); give the scenario file with "
                       "--scenario")
    text = deserialize_message(messages[found["scenario"]][-1], String).data
    try:
        return parse_scenario(yaml.safe_load(text))
    except (ConfigError, yaml.YAMLError) as exc:
        raise BagError(f"{path}: the bag's scenario does not parse: {exc}") from None


def _outcome(found, messages, series, scenario):
    """(status, steps, wall time, reason, plant mode) from the plant's last outcome on
    /diagnostics, or, without one, the steps the bag holds and status interrupted."""
    if "diagnostics" in found:
        for data in reversed(messages[found["diagnostics"]]):
            for st in deserialize_message(data, DiagnosticArray).status:
                values = {kv.key: kv.value for kv in st.values}
                if st.name.endswith(PLANT_STATUS) and "steps" in values:
                    return (Status(values["status"]), int(values["steps"]),
                            float(values["wall_time_s"]), values.get("reason", ""),
                            values.get("mode", "lockstep"))
    # the steps every required topic has (a recording cut short may hold a state unanswered)
    steps = min(scenario.steps, *(1 + max(round((s + 1e-9 * ns) / scenario.dt)
                                          for (s, ns), _ in series[name])
                                  for name in REQUIRED))
    return (Status.INTERRUPTED, steps, None,
            f"the bag ends at t = {steps * scenario.dt:.3f} s without the run's outcome "
            "(the recording stopped before the run ended)", "lockstep")
