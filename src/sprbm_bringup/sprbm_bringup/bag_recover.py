"""Recover a bag whose recorder was killed (SIGKILL, power loss): the MCAP file has no summary and
the folder no metadata.yaml, so no rosbag2 reader opens it.

  sprbm-bag-recover BAG [--out DIR]

BAG: the bag folder. In place, the partial file is kept as BAG/<name>.mcap.partial; with --out
(for a bag on a full disk) the closed bag is written to the new folder DIR and BAG is not touched.

What is on disk is a run of complete chunks (each with its schemas, channels and messages; the
recorder closes one every `flush_period` seconds, docs/faults.md) and perhaps a truncated last
record. This reads every complete chunk, stops at the first incomplete record, and writes the
messages again as a closed bag (MCAP with its summary, and metadata.yaml) in the same folder.
"""
from __future__ import annotations

import os
import struct
import sys

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_FOOTER, OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x02, 0x0F


class RecoverError(Exception):
    pass


def _records(buf, pos=0):
    """(opcode, body) of each complete record from pos; stops at a truncated one."""
    n = len(buf)
    while pos + 9 <= n:
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if pos + 9 + length > n:
            return
        yield op, buf[pos + 9:pos + 9 + length]
        pos += 9 + length


def _string(body, pos):
    (n,) = struct.unpack_from("<I", body, pos)
    return body[pos + 4:pos + 4 + n].decode(), pos + 4 + n


def read_partial(path):
    """{channel id: (topic, msgtype)} and [(channel id, log time, payload)] of the complete chunks
    of a partial MCAP file (uncompressed chunks, as the recorder writes them)."""
    with open(path, "rb") as fh:
        buf = fh.read()
    if not buf.startswith(MAGIC):
        raise RecoverError(f"{path}: not an MCAP file")
    channels, messages = {}, []
    for op, body in _records(buf, len(MAGIC)):
        if op in (OP_DATA_END, OP_FOOTER):
            break
        if op != OP_CHUNK:
            continue
        pos = 8 + 8 + 8 + 4                     # start, end, uncompressed size, crc
        compression, pos = _string(body, pos)
        if compression:
            raise RecoverError(f"{path}: compressed chunks ({compression}) are not handled")
        (size,) = struct.unpack_from("<Q", body, pos)
        records = body[pos + 8:pos + 8 + size]
        for rop, rbody in _records(records):
            if rop == OP_CHANNEL:
                cid, _schema = struct.unpack_from("<HH", rbody, 0)
                topic, p = _string(rbody, 4)
                channels[cid] = topic
            elif rop == OP_SCHEMA:
                continue
            elif rop == OP_MESSAGE:
                cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", rbody, 0)
                messages.append((cid, log_time, bytes(rbody[22:])))
    return channels, messages


def recover(bag, out=None):
    """Rewrite BAG (or write OUT) as a closed bag from the complete chunks of BAG's partial MCAP
    file; the number of messages recovered per topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from .recorder import typestore
    if not os.path.isdir(bag):
        raise RecoverError(f"{bag}: no such bag folder")
    if os.path.exists(os.path.join(bag, "metadata.yaml")):
        raise RecoverError(f"{bag}: has a metadata.yaml already (a closed bag: nothing to recover)")
    name = os.path.basename(os.path.normpath(bag))
    mcap = os.path.join(bag, f"{name}.mcap")
    partial = mcap + ".partial"
    if out is not None:
        if os.path.exists(out):
            raise RecoverError(f"{out} exists already")
        partial = partial if os.path.exists(partial) else mcap
        if not os.path.exists(partial):
            raise RecoverError(f"{bag}: no {name}.mcap in it")
        os.makedirs(out)
        name = os.path.basename(os.path.normpath(out))
        bag, mcap = out, os.path.join(out, f"{name}.mcap")
    elif not os.path.exists(partial):
        if not os.path.exists(mcap):
            raise RecoverError(f"{bag}: no {name}.mcap in it")
        os.replace(mcap, partial)
    channels, messages = read_partial(partial)
    from sprbm_sim import topics as T
    import sprbm_sim as ss
    types = dict(T.all_topics(ss.load_model()) + [(T.FAILED_MOTORS, "std_msgs/msg/String"),
                                                   (T.READY, "std_msgs/msg/String")])
    ts = typestore()
    tmp = os.path.join(bag, ".recovering")
    if os.path.exists(tmp):
        import shutil
        shutil.rmtree(tmp)
    writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns, counts = {}, {}
    for cid, topic in sorted(channels.items()):
        if topic not in types:
            raise RecoverError(f"{bag}: topic {topic} is not one of the graph's")
        conns[cid] = writer.add_connection(topic, types[topic], typestore=ts)
    for cid, t, data in messages:
        writer.write(conns[cid], t, data)
        counts[channels[cid]] = counts.get(channels[cid], 0) + 1
    writer.close()
    os.replace(os.path.join(tmp, ".recovering.mcap"), mcap)
    with open(os.path.join(tmp, "metadata.yaml")) as fh:
        meta = fh.read().replace(".recovering.mcap", f"{name}.mcap")
    with open(os.path.join(bag, "metadata.yaml"), "w") as fh:
        fh.write(meta)
    os.remove(os.path.join(tmp, "metadata.yaml"))
    os.rmdir(tmp)
    return counts


def main(argv=None):
    from sprbm_sim.cli import OneLineParser
    ap = OneLineParser(prog="sprbm-bag-recover", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag")
    ap.add_argument("--out", default=None, help="write the closed bag to this new folder instead of in place")
    args = ap.parse_args(argv)
    try:
        counts = recover(args.bag, args.out)
    except (RecoverError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"recovered {sum(counts.values())} messages on {len(counts)} topics into {args.out or args.bag}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
