"""``report`` on an MCAP bag cut anywhere (a writer killed, a copy interrupted): every complete
message is read, the run is reported ``interrupted`` with the steps it has, and a file without
a complete message is refused in one line."""

import os
import shutil
import struct
from pathlib import Path

import pytest
from conftest import new_domain

from aerial_ftc.cli import main
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import Status
from aerial_ftc.launcher import run_ros
from aerial_ftc.report import BagError, read_run

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
MAGIC = b"\x89MCAP0\r\n"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A recorded 1 s run (three chunks) and its full run."""
    s = load_scenario(CONTROLLER, duration=1.0)
    bag = tmp_path_factory.mktemp("run") / "bag"
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    result = run_ros(s, bag=bag, domain_id=new_domain())
    return bag, result


def _records(data: bytes) -> list[tuple[int, int]]:
    """(offset, opcode) of every top-level record of a whole MCAP file."""
    out, offset = [], len(MAGIC)
    while offset < len(data) - len(MAGIC):
        opcode, length = struct.unpack_from("<BQ", data, offset)
        out.append((offset, opcode))
        offset += 9 + length
    return out


def _cuts(data: bytes) -> list[int]:
    """Every ~5 % of the file, inside the magic and the header, around each chunk's end and
    just before the footer."""
    records = _records(data)
    chunk_ends = [nxt for (_, op), (nxt, _) in zip(records, records[1:]) if op == 0x06]
    footer = next(offset for offset, op in records if op == 0x02)
    return sorted({*range(0, len(data), len(data) // 20), 1, 7, 8, 9, 20, 30,
                   *(e + d for e in chunk_ends for d in (-1, 0, 1)), footer - 1, footer})


@pytest.mark.parametrize("with_metadata", [False, True], ids=["mcap_only", "with_metadata"])
def test_a_bag_cut_anywhere_reports_the_steps_it_holds(bag, tmp_path, with_metadata):
    path, result = bag
    mcap = next(path.glob("*.mcap"))
    data = mcap.read_bytes()
    first_chunk_end = next(nxt for (_, op), (nxt, _) in zip(_records(data), _records(data)[1:])
                           if op == 0x06)
    steps = []
    for cut in _cuts(data):
        d = tmp_path / f"cut{cut}"
        d.mkdir()
        (d / mcap.name).write_bytes(data[:cut])
        if with_metadata:
            shutil.copy(path / "metadata.yaml", d)
        if cut < first_chunk_end:            # no complete message: refused in one line
            with pytest.raises(BagError, match="no complete message|empty") as err:
                read_run(d)
            assert "\n" not in str(err.value)
            steps.append(0)
            continue
        run = read_run(d)
        if run.status is Status.INTERRUPTED:
            assert "without the run's outcome" in run.metrics["status_reason"]
        else:                                # the last chunk holds the plant's outcome
            assert run.status.value == result.metrics["status"], cut
            assert run.metrics["steps"] == result.metrics["steps"]
        steps.append(run.metrics["steps"])
    assert steps == sorted(steps), "steps must not decrease as the cut moves on"
    assert 0 in steps and 0 < min(s for s in steps if s) < result.metrics["steps"]
    assert steps[-1] == result.metrics["steps"]


def test_the_cli_reports_a_cut_bag_and_refuses_one_without_a_message(bag, tmp_path, capsys):
    path, _ = bag
    data = next(path.glob("*.mcap")).read_bytes()
    (tmp_path / "half.mcap").write_bytes(data[:len(data) * 3 // 4])
    assert main(["report", str(tmp_path / "half.mcap"), "--out", str(tmp_path / "r"),
                 "--no-figures"]) == 1            # a run that did not complete
    assert "interrupted" in capsys.readouterr().out
    (tmp_path / "head.mcap").write_bytes(data[:10])
    assert main(["report", str(tmp_path / "head.mcap"), "--out", str(tmp_path / "r2"),
                 "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "no complete message" in err and "Traceback" not in err and err.count("\n") == 1
