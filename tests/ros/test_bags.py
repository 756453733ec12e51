"""rosbag2 replay and recording by load_generator_node (sqlite3 and MCAP, via rosbags).

A bag made here (a four-contact geometry, then wrenches) is replayed against an
in-process solver and recorded into a bag of the other storage; the recording is read
back and checked against the CSV, and replayed once more (the round trip)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from conftest import WAIT_S, assert_balances, stamp_ns

pytest.importorskip("rosbags")


from geometry_msgs.msg import WrenchStamped
from test_load_generator import _generator, _run

from flrs_ros import bags
from flrs_ros import conversions as conv
from flrs_ros import load_generator_node as lg

pytestmark = pytest.mark.timeout(4 * WAIT_S)

#: Four contacts at +-x, +-y of the unit circle, normals inward: not the solver's
#: default three, so an answer with four forces that balance here used the replayed grasp.
POSITIONS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
NORMALS = -POSITIONS
FRICTION = np.full(4, 0.5)
WRENCHES = np.array(
    [[math.cos(t), math.sin(t), 0.0, 0.0, 0.0, 0.0] for t in np.arange(1, 7) * math.pi / 3.0]
)


def _geometry():
    return conv.geometry_from_lists(
        POSITIONS.ravel().tolist(), NORMALS.ravel().tolist(), FRICTION.tolist(), frame_id="object"
    )


def _wrench(q) -> WrenchStamped:
    msg = WrenchStamped()
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in q)
    return msg


def _make_bag(path, storage, wrenches=WRENCHES, *, geometry_at=0):
    """A bag as ``ros2 bag record /wrench /contact_geometry`` would hold it."""
    rec = bags.BagRecorder(path, storage)
    t = 1_000_000_000
    for k, q in enumerate(wrenches):
        if k == geometry_at:
            rec.write("/contact_geometry", _geometry(), t)
            t += 1000
        rec.write("/wrench", _wrench(q), t)
        t += 10_000_000
    rec.close()
    return path


def _read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# --------------------------------------------------------------------------------------
# Files only
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("storage", bags.STORAGES)
def test_bag_files_round_trip(tmp_path, storage):
    path = _make_bag(tmp_path / "b", storage, geometry_at=2)
    assert (path / "metadata.yaml").is_file()
    items = bags.read_replay(path)
    assert [i.kind for i in items] == ["wrench", "wrench", "geometry"] + ["wrench"] * 4
    got = [[i.msg.wrench.force.x, i.msg.wrench.force.y] for i in items if i.kind == "wrench"]
    np.testing.assert_array_equal(got, WRENCHES[:, :2])
    (geo,) = [i.msg for i in items if i.kind == "geometry"]
    assert [c.friction for c in geo.contacts] == FRICTION.tolist()
    assert [c.position.y for c in geo.contacts] == POSITIONS[:, 1].tolist()
    # The sequence: the geometry goes out before the wrench that followed it.
    q, before = lg.replay_sequence(items)
    np.testing.assert_array_equal(q, WRENCHES)
    assert list(before) == [2] and len(before[2]) == 1


def test_bag_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="cannot read bag"):
        bags.read_replay(tmp_path / "absent")
    with pytest.raises(ValueError, match="exists already"):
        bags.BagRecorder(_make_bag(tmp_path / "b", "mcap"))
    with pytest.raises(ValueError, match="storage 'zip'"):
        bags.BagRecorder(tmp_path / "c", "zip")
    rec = bags.BagRecorder(tmp_path / "two", "sqlite3")
    rec.write("/left/wrench", _wrench(WRENCHES[0]), 1)
    rec.write("/right/wrench", _wrench(WRENCHES[1]), 2)
    rec.close()
    with pytest.raises(ValueError, match="several .*WrenchStamped"):
        bags.read_replay(tmp_path / "two")
    items = bags.read_replay(tmp_path / "two", wrench_topic="/right/wrench")
    assert [i.msg.wrench.force.x for i in items] == [WRENCHES[1, 0]]
    with pytest.raises(ValueError, match="no .*WrenchStamped topic '/wrench'"):
        bags.read_replay(tmp_path / "two", wrench_topic="/wrench")
    rec = bags.BagRecorder(tmp_path / "geo-only", "mcap")
    rec.write("/contact_geometry", _geometry(), 1)
    rec.close()
    with pytest.raises(ValueError, match="no .*WrenchStamped topic"):
        bags.read_replay(tmp_path / "geo-only")
    nan = WRENCHES.copy()
    nan[1, 0] = math.nan
    with pytest.raises(ValueError, match="wrench 1 .*not finite"):
        lg.replay_sequence(bags.read_replay(_make_bag(tmp_path / "nan", "mcap", nan)))


def _corrupt(path, storage):
    """Damage a bag made by _make_bag so that it still opens but its messages do not
    read: bytes of an MCAP chunk overwritten, a sqlite3 row with a text timestamp and a
    row whose topic is gone (rosbags skips that one silently)."""
    if storage == "mcap":
        (f,) = path.glob("*.mcap")
        data = bytearray(f.read_bytes())
        mid = len(data) // 2
        data[mid - 256 : mid + 256] = b"\xa5" * 512
        f.write_bytes(bytes(data))
    else:
        import sqlite3

        (f,) = path.glob("*.db3")
        con = sqlite3.connect(f)
        con.execute("UPDATE messages SET timestamp = 'x' WHERE id = 3")
        con.commit()
        con.close()
    return path


@pytest.mark.parametrize("storage", bags.STORAGES)
def test_a_corrupt_bag_is_a_value_error_naming_the_file(tmp_path, storage):
    many = np.tile(WRENCHES, (40, 1))  # a few chunks' worth
    path = _corrupt(_make_bag(tmp_path / "bad", storage, many), storage)
    with pytest.raises(ValueError, match=f"cannot read bag {path}: corrupt or truncated"):
        bags.read_replay(path)


def test_a_bag_with_lost_rows_is_a_value_error(tmp_path):
    import sqlite3

    path = _make_bag(tmp_path / "lost", "sqlite3")
    (f,) = path.glob("*.db3")
    con = sqlite3.connect(f)
    con.execute("UPDATE messages SET topic_id = 99 WHERE id = 3")
    con.commit()
    con.close()
    with pytest.raises(ValueError, match=r"lists 7 messages .*only 6 could be read"):
        bags.read_replay(path)


def test_a_record_folder_that_cannot_be_made_is_a_value_error(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(ValueError, match=f"cannot record bag {tmp_path / 'file' / 'bag'}"):
        bags.BagRecorder(tmp_path / "file" / "bag")
    # Not there for Path.exists (a dangling link), there for rosbags' Writer.
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    with pytest.raises(ValueError, match=f"cannot record bag {tmp_path / 'link'}"):
        bags.BagRecorder(tmp_path / "link", "sqlite3")


def test_the_console_script_reports_bad_bags_in_one_line_and_exits_2(tmp_path, child_env):
    import subprocess

    from procs import node_command, ros_args

    cmd = node_command("load_generator_node", "flrs_ros.load_generator_node")
    bad = _corrupt(_make_bag(tmp_path / "bad", "mcap", np.tile(WRENCHES, (40, 1))), "mcap")
    (tmp_path / "file").write_text("not a folder")
    cases = [
        (["sequence:=bag", f"bag_path:={bad}"], f"cannot read bag {bad}"),
        (
            [f"record:={tmp_path / 'file' / 'rec'}"],
            f"cannot record bag {tmp_path / 'file' / 'rec'}",
        ),
    ]
    for params, words in cases:
        out = subprocess.run(
            ros_args(cmd, params + [f"output:={tmp_path / 'o.csv'}", "discovery_timeout:=60.0"]),
            env=child_env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=4 * WAIT_S,
        )
        assert out.returncode == lg.EXIT_SETUP, out.stdout + out.stderr
        assert "Traceback" not in out.stderr, out.stderr
        (line,) = [x for x in out.stderr.splitlines() if words in x]
        assert line.startswith("load_generator_node: "), out.stderr
        assert not (tmp_path / "o.csv").exists()


# --------------------------------------------------------------------------------------
# Replay and record with a solver in this process
# --------------------------------------------------------------------------------------


def _check_answers(rows):
    assert len(rows) == len(WRENCHES)
    for r, q in zip(rows, WRENCHES):
        assert r["outcome"] == "answered" and r["converged"] == "1", r
        np.testing.assert_allclose(
            [float(r[k]) for k in ("fx", "fy", "fz", "tx", "ty", "tz")], q, rtol=0, atol=0
        )
        F = np.array([[float(r[f"f{j}_{a}"]) for a in "xyz"] for j in range(4)])
        assert_balances(POSITIONS, NORMALS, FRICTION, F, q)


@pytest.mark.parametrize("storage,record_storage", [("sqlite3", "mcap"), ("mcap", "sqlite3")])
def test_replay_record_and_replay_the_recording(
    ros_context, solver, tmp_path, storage, record_storage
):
    source = _make_bag(tmp_path / "source", storage)
    s = solver(answer_every_command=True, command_timeout=0.0)
    gen = _generator(
        ros_context,
        tmp_path,
        sequence="bag",
        bag_path=str(source),
        record=str(tmp_path / "recorded"),
        record_storage=record_storage,
        rate=100.0,
        start_delay=0.2,
    )
    _run(ros_context, [s, gen], gen)
    assert gen.exit_code == 0 and gen.summary["answered"] == len(WRENCHES)
    rows = _read_csv(tmp_path / "out.csv")
    _check_answers(rows)  # four forces that balance with the replayed geometry

    # The recording: every command as sent, the geometry, and the answers.
    meta = (tmp_path / "recorded" / "metadata.yaml").read_text()
    assert f"storage_identifier: {record_storage}" in meta
    items = bags.read_replay(tmp_path / "recorded")
    sent = [i for i in items if i.kind == "wrench"]
    assert [stamp_ns(i.msg.header.stamp) for i in sent] == [int(r["stamp_ns"]) for r in rows]
    np.testing.assert_array_equal([conv.wrench_to_array(i.msg) for i in sent], WRENCHES)
    (geo,) = [i for i in items if i.kind == "geometry"]
    assert geo.timestamp < sent[0].timestamp and len(geo.msg.contacts) == 4
    from flrs_interfaces.msg import ContactForces
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "recorded") as reader:
        conns = [c for c in reader.connections if c.msgtype == bags.FORCES_TYPE]
        assert [c.topic for c in conns] == ["/contact_forces"]
        answers = [
            deserialize_message(bytes(raw), ContactForces)
            for _, _, raw in reader.messages(connections=conns)
        ]
    answered = {stamp_ns(a.command_stamp) for a in answers if a.converged}
    assert {int(r["stamp_ns"]) for r in rows} <= answered
    assert all(len(a.forces) == 4 for a in answers if a.converged)

    # Round trip: the recording replays as the source did.
    gen2 = _generator(
        ros_context,
        tmp_path,
        sequence="bag",
        bag_path=str(tmp_path / "recorded"),
        output=str(tmp_path / "again.csv"),
        rate=100.0,
        start_delay=0.2,
    )
    _run(ros_context, [s, gen2], gen2)
    assert gen2.exit_code == 0
    _check_answers(_read_csv(tmp_path / "again.csv"))
    gen.destroy_node()
    gen2.destroy_node()


def test_service_mode_records_requests_and_results(ros_context, solver, tmp_path):
    s = solver()
    gen = _generator(
        ros_context,
        tmp_path,
        mode="service",
        sequence="random",
        count=5,
        seed=1,
        rate=100.0,
        record=str(tmp_path / "svc"),
    )
    _run(ros_context, [s, gen], gen)
    assert gen.summary["answered"] == 5
    items = bags.read_replay(tmp_path / "svc")
    np.testing.assert_array_equal(
        [conv.wrench_to_array(i.msg) for i in items], lg.random_wrenches(5, seed=1)
    )
    assert gen.recorder.counts == {"/wrench": 5, "/contact_forces": 5}
    gen.destroy_node()


def test_bag_parameters_are_checked(ros_context, tmp_path):
    with pytest.raises(ValueError, match="bag_path"):
        _generator(ros_context, tmp_path, sequence="bag")
    with pytest.raises(ValueError, match="record_storage"):
        _generator(ros_context, tmp_path, record=str(tmp_path / "r"), record_storage="zip")
    assert not (tmp_path / "r").exists()
    _make_bag(tmp_path / "taken", "mcap")
    with pytest.raises(ValueError, match="exists already"):
        _generator(ros_context, tmp_path, record=str(tmp_path / "taken"))


def test_service_mode_replay_sends_the_geometry_in_each_request(ros_context, solver, tmp_path):
    source = _make_bag(tmp_path / "source", "mcap", geometry_at=0)
    s = solver()
    gen = _generator(
        ros_context,
        tmp_path,
        mode="service",
        sequence="bag",
        bag_path=str(source),
        rate=100.0,
        record=str(tmp_path / "rec"),
    )
    _run(ros_context, [s, gen], gen)
    assert gen.exit_code == 0
    _check_answers(_read_csv(tmp_path / "out.csv"))
    assert [i.kind for i in bags.read_replay(tmp_path / "rec")] == ["geometry"] + ["wrench"] * len(
        WRENCHES
    )
    gen.destroy_node()


@pytest.mark.parametrize("mode", ["topic", "service"])
def test_a_recording_that_fails_mid_run_stops_and_the_run_goes_on(
    ros_context, solver, tmp_path, capfd, mode
):
    s = solver(answer_every_command=True, command_timeout=0.0)
    gen = _generator(
        ros_context,
        tmp_path,
        mode=mode,
        sequence="random",
        count=12,
        seed=2,
        rate=100.0,
        record=str(tmp_path / "rec"),
    )
    writer = gen.recorder._writer
    real_write, calls = writer.write, []

    def full_disk(*args):
        calls.append(args)
        if len(calls) > 3:
            raise OSError(28, "No space left on device")
        return real_write(*args)

    writer.write = full_disk
    _run(ros_context, [s, gen], gen)
    assert gen.summary["answered"] == 12 and gen.exit_code == lg.EXIT_OK
    assert len(_read_csv(tmp_path / "out.csv")) == 12
    assert len(calls) == 4, "the recorder was still written to after it failed"
    assert gen.recorder.closed and "No space left on device" in gen.recording_error
    out, err = capfd.readouterr()
    (row,) = [x for x in out.splitlines() if x.startswith("recorded")]
    assert "recording FAILED" in row and "No space left on device" in row, row
    logged = [x for x in (out + err).splitlines() if "failed, stopped recording" in x]
    assert len(logged) == 1 and "[ERROR]" in logged[0], logged
    # What was written before the failure is a readable bag.
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "rec") as reader:
        assert len(list(reader.messages())) == 3
    gen.destroy_node()
