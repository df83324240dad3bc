"""sprbm-bag-recover on the mcap library: a bag whose recorder was killed (an MCAP file cut short,
no summary, no metadata.yaml) is made readable again from its complete chunks, compressed (lz4,
zstd) or not, with the message definitions and offered QoS profiles the file itself stores; the
messages of the chunk that was cut are the only ones lost."""
import os

import numpy as np
import pytest

from sprbm_bringup.bag_recover import RecoverError, main, read_partial, recover
from sprbm_bringup.bag_report import read_bag

QOS = ("- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: transient_local\n"
       "  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: automatic\n"
       "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false\n")


def _killed_bag(folder, compression, n=400, keep=0.6):
    """A bag folder as a killed recorder leaves it: MotorTorques messages on two topics in chunks
    of ~2 kB (the mcap library's writer, `compression`), the file cut at `keep` of its length.
    Returns the torques written, per topic."""
    from mcap.writer import CompressionType, Writer
    from rclpy.serialization import serialize_message
    from sprbm_bringup.recorder import typestore
    from sprbm_interfaces.msg import MotorTorques
    ts = typestore()
    msgdef, _ = ts.generate_msgdef("sprbm_interfaces/msg/MotorTorques", ros_version=2)
    os.makedirs(folder)
    path = os.path.join(folder, os.path.basename(folder) + ".mcap")
    written = {"/r1/motor_torques": [], "/r2/motor_torques": []}
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=2048, compression=getattr(CompressionType, compression))
        w.start(profile="ros2")
        sid = w.register_schema("sprbm_interfaces/msg/MotorTorques", "ros2msg", msgdef.encode())
        chans = {t: w.register_channel(t, "cdr", sid, {"offered_qos_profiles": QOS}) for t in written}
        rng = np.random.default_rng(4)
        for k in range(n):
            for t, c in chans.items():
                u = rng.standard_normal(7)
                w.add_message(c, k * 1_000_000, serialize_message(MotorTorques(step=k, torque=u.tolist())), k * 1_000_000)
                written[t].append(u)
        w.finish()
    size = os.path.getsize(path)
    with open(path, "r+b") as fh:
        fh.truncate(int(keep * size))
    return written


@pytest.mark.parametrize("compression", ["NONE", "LZ4", "ZSTD"])
def test_a_killed_bag_is_recovered_from_its_complete_chunks(tmp_path, compression):
    bag = str(tmp_path / "bag")
    written = _killed_bag(bag, compression)
    counts = recover(bag)
    msgs = read_bag(bag)
    for topic, us in written.items():
        got = msgs[topic[1:]]               # read_bag: graph names (relative to the robot's namespace, here /)
        assert 0 < len(got) < len(us) and counts[topic] == len(got)
        assert [int(m.step) for m in got] == list(range(len(got)))           # complete chunks, in order
        assert np.array_equal(np.array([m.torque for m in got]), np.array(us[:len(got)]))
    from rosbags.rosbag2 import Reader
    with Reader(bag) as r:
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert all(q and q[0].durability.name == "TRANSIENT_LOCAL" and q[0].depth == 1000 for q in qos.values())
    assert os.path.exists(os.path.join(bag, "bag.mcap.partial"))              # the cut file is kept


def test_recovery_into_another_folder_leaves_the_bag_alone(tmp_path):
    bag, out = str(tmp_path / "bag"), str(tmp_path / "elsewhere")
    _killed_bag(bag, "ZSTD")
    before = sorted(os.listdir(bag))
    assert main([bag, "--out", out]) == 0
    assert sorted(os.listdir(bag)) == before and len(read_bag(out)["r1/motor_torques"]) > 0


def test_what_is_not_a_killed_bag_is_a_one_line_error(tmp_path):
    with pytest.raises(RecoverError, match="no such bag folder"):
        recover(str(tmp_path / "none"))
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(RecoverError, match="not an MCAP file"):
        read_partial(str(tmp_path / "junk" / "junk.mcap"))
    assert main([str(tmp_path / "none")]) == 2
