"""Runs as data: the bag a ROS run records, read by an independent reader and by ``report``."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import new_domain
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory

from aerial_ftc.cli import main
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import Status
from aerial_ftc.launcher import run_ros
from aerial_ftc.report import BagError, read_run
from aerial_ftc.runs import SERIES

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
#: every topic a run with the observer records, and its type
TOPICS = {"/state": "nav_msgs/msg/Odometry", "/ground_truth/state": "nav_msgs/msg/Odometry",
          "/ground_truth/disturbance": "geometry_msgs/msg/AccelStamped",
          "/rotor_lifts": "sensor_msgs/msg/JointState",
          "/fault_estimate": "geometry_msgs/msg/Vector3Stamped",
          "/disturbance_estimate": "geometry_msgs/msg/Vector3Stamped",
          "/fault/injected": "geometry_msgs/msg/Vector3Stamped",
          "/controller/sliding_surface": "geometry_msgs/msg/TwistStamped",
          "/controller/adaptive_gain": "geometry_msgs/msg/AccelStamped",
          "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
          "/clock": "rosgraph_msgs/msg/Clock", "/scenario": "std_msgs/msg/String"}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One short recorded run of the paper's controller scenario (fault at 0.3 s)."""
    s = load_scenario(CONTROLLER, duration=0.6).with_overrides(
        faults=[{"channel": "roll", "profile": "step", "schedule": [[0.3, 0.15]]}])
    bag = tmp_path_factory.mktemp("run") / "bag"
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    result = run_ros(s, bag=bag, domain_id=new_domain())
    return result, bag


def _published(result) -> dict:
    """Messages published per recorded topic, as the run counted them."""
    counts = {f"/{SERIES[name][0]}": n for name, n in result.metrics["messages"].items()}
    counts["/clock"] = result.metrics["steps"]
    return counts


def test_the_bag_opens_with_an_independent_reader_and_holds_every_message(recorded):
    result, bag = recorded
    assert result.status is Status.OK
    counts, decoded = {}, {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        qos = {ch.topic: yaml.safe_load(ch.metadata["offered_qos_profiles"])
               for ch in summary.channels.values()}
        for _, channel, _, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            decoded.setdefault(channel.topic, msg)
    assert types == TOPICS
    for topic, n in _published(result).items():      # lockstep: nothing lost
        assert counts[topic] == n == result.metrics["steps"], topic
    assert counts["/scenario"] == 1 and counts["/diagnostics"] >= 4
    for topic, profiles in qos.items():             # the publishers' real offered QoS
        assert profiles and all(p["reliability"] in ("reliable", "best_effort")
                                for p in profiles), topic
    assert qos["/scenario"][0]["durability"] == "transient_local"
    assert decoded["/rotor_lifts"].name == ["rotor_1", "rotor_2", "rotor_3", "rotor_4"]
    assert (decoded["/state"].header.frame_id == "world"
            and decoded["/state"].child_frame_id == "base_link")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in meta["topics_with_message_count"]} == counts


def test_bag_timestamps_are_the_sim_time_of_each_message(recorded):
    _, bag = recorded
    with open(next(bag.glob("*.mcap")), "rb") as f:
        times = [m.log_time for _, ch, m in make_reader(f).iter_messages(topics=["/rotor_lifts"])]
    assert times == [k * 1_000_000 for k in range(len(times))]     # dt = 1 ms from t = 0


def test_report_on_the_bag_equals_the_run(recorded, tmp_path):
    result, bag = recorded
    assert main(["report", str(bag), "--out", str(tmp_path / "report"), "--no-figures"]) == 0
    reported = json.loads((tmp_path / "report" / "metrics.json").read_text())
    ran = json.loads(json.dumps(result.metrics))
    reported.pop("config")
    assert reported == ran
    assert reported["fault_estimation"]["roll"]["rmse"] is not None


def _rewrite(src: Path, dst: Path, storage: str, reserialize: bool):
    """The bag's messages into a new bag, as another recorder would write them: optionally
    re-serialized by rclpy (padding bytes and all), stamped with made-up receive times, topic
    by topic instead of in time order."""
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from aerial_ftc.nodes.recorder import _message_class
    typestore = get_typestore(Stores.ROS2_KILTED)
    with Reader(src) as reader, Writer(dst, version=9,
                                       storage_plugin=StoragePlugin[storage.upper()]) as writer:
        for c in reader.connections:
            out = writer.add_connection(c.topic, c.msgtype, typestore=typestore,
                                        offered_qos_profiles=c.ext.offered_qos_profiles)
            kind = _message_class(c.msgtype)
            for i, (_, _, data) in enumerate(reader.messages(connections=[c])):
                if reserialize:
                    data = serialize_message(deserialize_message(bytes(data), kind))
                writer.write(out, 1_700_000_000_000_000_000 + 1_000_000 * i + 7, data)


@pytest.mark.parametrize("storage, reserialize",
                         [("sqlite3", False), ("sqlite3", True), ("mcap", True)])
def test_a_bag_written_by_another_recorder_reports_the_same(recorded, tmp_path, storage,
                                                            reserialize):
    result, bag = recorded
    other = tmp_path / "other"
    _rewrite(bag, other, storage, reserialize)
    assert read_run(other).metrics == result.metrics


def test_the_recorder_writes_sqlite3_bags_too(tmp_path, domain_id):
    s = load_scenario(CONTROLLER, duration=0.3)
    result = run_ros(s, bag=tmp_path / "bag", storage="sqlite3", domain_id=domain_id)
    assert list((tmp_path / "bag").glob("*.db3"))
    assert read_run(tmp_path / "bag").metrics == result.metrics


def _start_run(tmp_path, domain_id, duration=20.0, **env):
    out = tmp_path / "run"
    environment = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "AERIAL_FTC_BAG_WRITER_LOG": "1",
                   **env}
    proc = subprocess.Popen([sys.executable, "-m", "aerial_ftc", "sim", "--duration", str(duration),
                             "--out", str(out), "--no-figures"], env=environment,
                            start_new_session=True, stderr=subprocess.PIPE, text=True)
    flushed = []
    deadline = time.monotonic() + 60
    while len(flushed) < 2 and time.monotonic() < deadline:   # two flushes: well into the run
        line = proc.stderr.readline()
        if line.startswith("bag_writer: flushed"):
            flushed.append(int(line.split()[-1]))
    assert len(flushed) == 2, "the run never flushed its bag"
    return proc, out / "bag", flushed


def test_a_run_killed_mid_way_leaves_a_complete_bag(tmp_path, domain_id):
    """SIGKILL of the ROS process: its writer process sees the end of its input and closes
    the bag, with everything the recorder had taken."""
    proc, bag, flushed = _start_run(tmp_path, domain_id)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    proc.stderr.read()
    deadline = time.monotonic() + 30
    while not (bag / "metadata.yaml").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    run = read_run(bag)
    assert (run.status is Status.INTERRUPTED
            and "without the run's outcome" in run.metrics["status_reason"])
    total = sum(t["message_count"] for t in yaml.safe_load((bag / "metadata.yaml").read_text())
                ["rosbag2_bagfile_information"]["topics_with_message_count"])
    assert total >= flushed[-1]
    steps = run.metrics["steps"]
    assert 0 < steps < 20000
    # a prefix of the run: every lockstep topic has every step up to where it stopped, but one
    for name in ("state", "measured", "command", "rho", "rho_hat"):
        assert steps - 1 <= run.metrics["messages"][name] <= steps + 1, name


def test_a_recorder_killed_with_its_writer_leaves_a_readable_bag(tmp_path, domain_id):
    """SIGKILL of everything: the MCAP file has no index and no footer; an independent
    reader and report read every message up to the last flush."""
    proc, bag, flushed = _start_run(tmp_path, domain_id)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    assert not (bag / "metadata.yaml").exists()
    count = 0
    with open(next(bag.glob("*.mcap")), "rb") as f:
        try:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                count += 1
        except Exception:        # the file ends mid-record: everything before it was read
            pass
    assert count >= flushed[-1] > 0
    run = read_run(bag)
    assert run.status is Status.INTERRUPTED
    assert sum(run.metrics["messages"].values()) + run.metrics["steps"] <= count     # + /clock
    assert run.metrics["steps"] > 0 and run.metrics["messages"]["command"] >= run.metrics["steps"]


# --- bad input ------------------------------------------------------------------------------

def test_report_says_what_is_wrong_with_a_bag(recorded, tmp_path, capsys):
    _, bag = recorded
    with pytest.raises(BagError, match="no such bag"):
        read_run(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="holds no bag"):
        read_run(tmp_path / "empty")
    (tmp_path / "zero.mcap").write_bytes(b"")
    with pytest.raises(BagError, match="empty"):
        read_run(tmp_path / "zero.mcap")
    mcap = next(bag.glob("*.mcap")).read_bytes()
    (tmp_path / "cut.mcap").write_bytes(mcap[:60])
    with pytest.raises(BagError, match="no messages|not a readable"):
        read_run(tmp_path / "cut.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(BagError, match="not a readable MCAP"):
        read_run(tmp_path / "junk.mcap")
    # a bag without the topics a run needs
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore
    with Writer(tmp_path / "clock_only", version=9) as w:
        c = w.add_connection("/clock", "rosgraph_msgs/msg/Clock",
                             typestore=get_typestore(Stores.ROS2_KILTED))
        w.write(c, 0, b"\x00\x01\x00\x00" + bytes(8))
    with pytest.raises(BagError, match="no messages on ground_truth/state, state, rotor_lifts, "
                                       "fault/injected"):
        read_run(tmp_path / "clock_only")
    # the CLI: exit code 2 and the reason, no traceback
    assert main(["report", str(tmp_path / "clock_only"), "--out", str(tmp_path / "r")]) == 2
    assert "no messages on ground_truth/state" in capsys.readouterr().err


def test_an_existing_bag_or_report_is_never_overwritten_without_force(recorded, tmp_path, capsys):
    _, bag = recorded
    out = tmp_path / "report"
    assert main(["report", str(bag), "--out", str(out), "--no-figures"]) == 0
    before = (out / "metrics.json").read_text()
    assert main(["report", str(bag), "--out", str(out), "--no-figures"]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert (out / "metrics.json").read_text() == before
    import rclpy
    from rclpy.context import Context

    from aerial_ftc.nodes.recorder import RecorderNode
    context = Context()
    rclpy.init(context=context, domain_id=new_domain())
    try:
        with pytest.raises(FileExistsError, match="force"):
            RecorderNode(str(bag), context=context)
    finally:
        rclpy.try_shutdown(context=context)
    assert (bag / "metadata.yaml").exists()


def test_a_bag_that_misses_steps_is_refused_with_what_is_missing(recorded, tmp_path):
    """A recorder that started late (or a lossy QoS) leaves gaps: no metrics from them."""
    from rosbags.rosbag2 import Reader, Writer
    from rosbags.typesys import Stores, get_typestore
    _, bag = recorded
    typestore = get_typestore(Stores.ROS2_KILTED)
    with Reader(bag) as reader, Writer(tmp_path / "gaps", version=9) as writer:
        for c in reader.connections:
            out = writer.add_connection(c.topic, c.msgtype, typestore=typestore,
                                        offered_qos_profiles=c.ext.offered_qos_profiles)
            for i, (_, t, data) in enumerate(reader.messages(connections=[c])):
                if c.topic != "/rotor_lifts" or not 100 <= i < 110:
                    writer.write(out, t, data)
    with pytest.raises(BagError, match=r"rotor_lifts misses 10 of the run's 600 steps "
                                       r"\(the first at t = 0.100 s\)"):
        read_run(tmp_path / "gaps")
