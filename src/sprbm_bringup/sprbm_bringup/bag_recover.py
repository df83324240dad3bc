"""Recover a bag whose recorder was killed (SIGKILL, power loss): the MCAP file has no summary and
the folder no metadata.yaml, so no rosbag2 reader opens it.

  sprbm-bag-recover BAG [--out DIR]

BAG: the bag folder. In place, the partial file is kept as BAG/<name>.mcap.partial; with --out
(for a bag on a full disk) the closed bag is written to the new folder DIR and BAG is not touched.

What is on disk is a run of complete chunks (each with its schemas, channels and messages; the
recorder closes one every `flush_period` seconds, docs/faults.md) and perhaps a truncated last
record. This reads every complete record with the mcap library's streaming reader (compressed
chunks too), stops at the first incomplete one, and writes the messages again as a closed bag
(MCAP with its summary, and metadata.yaml) in the same folder, with the message definitions and
the offered QoS profiles that the file itself stores.
"""
from __future__ import annotations

import os
import struct
import sys


class RecoverError(Exception):
    pass


def read_partial(path):
    """What the complete records of a partial MCAP file hold, read by the mcap library's streaming
    reader (chunks compressed with lz4 or zstd included): ({schema id: (name, encoding, text)},
    {channel id: (topic, schema id, metadata)}, [(channel id, log time, payload)]). Reading stops
    at the first incomplete record, where the recorder was killed."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, DataEnd, Footer, Message, Schema
    from mcap.stream_reader import StreamReader
    schemas, channels, messages = {}, {}, []
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = (rec.name, rec.encoding, rec.data.decode())
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, rec.schema_id, dict(rec.metadata))
                elif isinstance(rec, Message):
                    messages.append((rec.channel_id, rec.log_time, bytes(rec.data)))
                elif isinstance(rec, (DataEnd, Footer)):
                    break
        except McapError as exc:
            if not schemas and not channels and not messages:
                raise RecoverError(f"{path}: not an MCAP file ({exc})") from None
        except (EOFError, struct.error, ValueError, OSError, MemoryError):    # a truncated or damaged last record
            pass
    return schemas, channels, messages


def _typestore(schemas, bag):
    """A typestore with the message definitions stored in the file itself (its schemas), so that
    any bag the recorder wrote is recovered whatever the graph's topics and types were."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.EMPTY)
    for name, encoding, text in schemas.values():
        if encoding != "ros2msg":
            raise RecoverError(f"{bag}: schema {name} is encoded {encoding!r}, not ros2msg")
        ts.register(get_types_from_msg(text, name))
    return ts


def recover(bag, out=None):
    """Rewrite BAG (or write OUT) as a closed bag from the complete chunks of BAG's partial MCAP
    file; the number of messages recovered per topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer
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
    schemas, channels, messages = read_partial(partial)
    from rosbags.rosbag2.metadata import parse_qos
    ts = _typestore(schemas, bag)
    tmp = os.path.join(bag, ".recovering")
    if os.path.exists(tmp):
        import shutil
        shutil.rmtree(tmp)
    writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns, counts = {}, {}
    for cid, (topic, sid, meta) in sorted(channels.items()):
        if sid not in schemas:
            raise RecoverError(f"{bag}: channel {topic} names schema {sid}, which the file does not hold")
        conns[cid] = writer.add_connection(topic, schemas[sid][0], typestore=ts,
                                           offered_qos_profiles=parse_qos(meta.get("offered_qos_profiles", "")))
    for cid, t, data in messages:
        if cid not in conns:
            continue                    # a message whose channel record was lost with the file's end
        writer.write(conns[cid], t, data)
        topic = channels[cid][0]
        counts[topic] = counts.get(topic, 0) + 1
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
