"""An independent reader of a ylgs recording (tests/it/recording.rs).

Reads an MCAP file with Python's own `mcap` package (not ylgs's code),
decodes every /camera/image message with `mcap-protobuf-support` (from the
schema the file carries) and its JPEG with OpenCV, parses the JSON channels
and prints one JSON object of what it found.

  read_mcap.py FILE            the whole file, through its summary
  read_mcap.py FILE --stream   record by record from the start, stopping at
                               the first error (a file cut off mid-write)
"""

import json
import sys

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap.records import Message, Channel, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory


def whole(path):
    out = {"topics": {}, "schemas": {}, "images_decoded": 0, "image_shape": None,
           "events": [], "json_errors": 0, "log_time_ns": [None, None]}
    factory = DecoderFactory()
    decoders = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        out["summary_messages"] = summary.statistics.message_count if summary and summary.statistics else None
        out["chunks"] = len(summary.chunk_indexes) if summary else 0
        out["compression"] = sorted({c.compression for c in summary.chunk_indexes}) if summary else []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            t = channel.topic
            out["topics"][t] = out["topics"].get(t, 0) + 1
            out["schemas"][t] = [schema.name if schema else None, schema.encoding if schema else None,
                                 channel.message_encoding]
            lo, hi = out["log_time_ns"]
            out["log_time_ns"] = [message.log_time if lo is None else min(lo, message.log_time),
                                  message.log_time if hi is None else max(hi, message.log_time)]
            if channel.message_encoding == "protobuf":
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                img = decoders[channel.id](message.data)
                assert img.format == "jpeg", img.format
                pixels = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
                stamp = img.timestamp.seconds * 1_000_000_000 + img.timestamp.nanos
                if pixels is not None and stamp == message.log_time:
                    out["images_decoded"] += 1
                    out["image_shape"] = list(pixels.shape)
            else:
                try:
                    v = json.loads(message.data)
                except ValueError:
                    out["json_errors"] += 1
                    continue
                if t == "/events":
                    out["events"].append(v.get("event"))
        out["attachments"] = sorted(a.name for a in reader.iter_attachments())
        out["metadata"] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return out


def stream(path):
    out = {"messages": 0, "images": 0, "error": None}
    channels = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    out["messages"] += 1
                    if channels.get(record.channel_id) == "/camera/image":
                        out["images"] += 1
        except Exception as e:  # the cut: the reader stops here
            out["error"] = type(e).__name__ + ": " + str(e)
    return out


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[2] == "--stream":
        print(json.dumps(stream(sys.argv[1])))
    else:
        print(json.dumps(whole(sys.argv[1])))
