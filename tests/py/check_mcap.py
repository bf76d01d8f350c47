#!/usr/bin/env python3
"""Independent check of a recording: reads it with the Python `mcap` package
and validates it with `jsonschema`, sharing no code with the Rust side.

Checks, per channel: Foxglove's JSON-schema subset (object root, no $ref, one
type per field, no unions, base64 bytes marked contentEncoding); every
message validates against its schema; sequence numbers are 0, 1, 2, ...
(gapless); log_time (simulation time) never decreases; and each process's
`finished` lifecycle message names exactly the number of messages recorded
on each of its channels.

Prints a JSON summary on stdout; exits 1 with the reasons on any failure.
"""
import base64
import json
import sys
from collections import defaultdict

from jsonschema import Draft7Validator
from mcap.reader import make_reader


def foxglove_violations(schema, at=""):
    out = []
    if isinstance(schema, dict):
        for k, v in schema.items():
            here = f"{at}/{k}"
            if k in ("$ref", "$defs", "definitions"):
                out.append(f"{here}: subschemas must be inline")
            if k == "type" and not isinstance(v, str):
                out.append(f"{here}: one type per field, got {v}")
            if k in ("anyOf", "oneOf", "allOf"):
                out.append(f"{here}: unions are not decoded")
            if k == "contentEncoding" and v != "base64":
                out.append(f"{here}: bytes must be base64")
            if k == "properties" and isinstance(v, dict):
                # keys are field names (a field may be called "type"), values schemas
                for name, sub in v.items():
                    out += foxglove_violations(sub, f"{here}/{name}")
            else:
                out += foxglove_violations(v, here)
    elif isinstance(schema, list):
        for i, v in enumerate(schema):
            out += foxglove_violations(v, f"{at}/{i}")
    return out


# Foxglove's published definitions: field → JSON type of the decoded value
FOXGLOVE_FIELDS = {
    "foxglove.Grid": {
        "timestamp": dict, "frame_id": str, "pose": dict, "column_count": int,
        "cell_size": dict, "row_stride": int, "cell_stride": int, "fields": list, "data": str,
    },
    "foxglove.Log": {
        "timestamp": dict, "level": int, "message": str, "name": str, "file": str, "line": int,
    },
    "foxglove.PointCloud": {
        "timestamp": dict, "frame_id": str, "pose": dict, "point_stride": int, "fields": list, "data": str,
    },
}


def check_foxglove(schema_name, schema, data, where):
    """The well-known types carry exactly Foxglove's fields, well formed."""
    want = FOXGLOVE_FIELDS[schema_name]
    out = []
    if set(data) != set(want):
        out.append(f"{where}: fields {sorted(data)} are not {schema_name}'s {sorted(want)}")
        return out
    for k, t in want.items():
        if not isinstance(data[k], t):
            out.append(f"{where}: {k} is {type(data[k]).__name__}, want {t.__name__}")
    ts = data["timestamp"]
    if set(ts) != {"sec", "nsec"} or not (0 <= ts["nsec"] < 10**9):
        out.append(f"{where}: timestamp {ts} is not {{sec, nsec}}")
    if schema_name == "foxglove.Log" and not 0 <= data["level"] <= 5:
        out.append(f"{where}: level {data['level']} not a foxglove.LogLevel")
    if schema_name == "foxglove.PointCloud":
        if schema["properties"]["data"].get("contentEncoding") != "base64":
            out.append(f"{where}: data is not marked contentEncoding base64")
        raw = base64.b64decode(data["data"], validate=True)
        stride = data["point_stride"]
        if stride <= 0 or len(raw) % stride:
            out.append(f"{where}: {len(raw)} data bytes are not whole points of {stride}")
        size = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}
        for f in data["fields"]:
            if set(f) != {"name", "offset", "type"} or f["type"] not in size or f["offset"] + size[f["type"]] > stride:
                out.append(f"{where}: field {f} is not a foxglove.PackedElementField inside the point")
    if schema_name == "foxglove.Grid":
        if schema["properties"]["data"].get("contentEncoding") != "base64":
            out.append(f"{where}: data is not marked contentEncoding base64")
        raw = base64.b64decode(data["data"], validate=True)
        rows = len(raw) // data["row_stride"] if data["row_stride"] else 0
        if rows * data["row_stride"] != len(raw) or data["column_count"] * data["cell_stride"] > data["row_stride"]:
            out.append(f"{where}: {len(raw)} data bytes do not fit the strides")
        for f in data["fields"]:
            if set(f) != {"name", "offset", "type"} or not 1 <= f["type"] <= 8:
                out.append(f"{where}: field {f} is not a foxglove.PackedElementField")
        p = data["pose"]
        if set(p) != {"position", "orientation"} or set(p["orientation"]) != {"x", "y", "z", "w"}:
            out.append(f"{where}: pose {p} is not a foxglove.Pose")
    return out


def main(path):
    errors = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            print(f"{path}: no summary section", file=sys.stderr)
            return 1
        validators = {}
        schemas_by_channel = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas[ch.schema_id]
            if schema.encoding != "jsonschema" or ch.message_encoding != "json":
                errors.append(f"{ch.topic}: encodings {schema.encoding}/{ch.message_encoding}")
                continue
            doc = json.loads(schema.data)
            if doc.get("type") != "object":
                errors.append(f"{ch.topic}: schema root is not an object")
            errors += [f"{ch.topic}: {v}" for v in foxglove_violations(doc)]
            Draft7Validator.check_schema(doc)
            validators[cid] = Draft7Validator(doc)
            schemas_by_channel[cid] = (schema.name, doc)
        seqs = defaultdict(list)
        last_log = {}
        finished = {}
        for _, ch, msg in reader.iter_messages(log_time_order=False):
            data = json.loads(msg.data)
            for e in validators[ch.id].iter_errors(data):
                errors.append(f"{ch.topic} #{msg.sequence}: {e.message}")
            seqs[ch.topic].append(msg.sequence)
            name, doc = schemas_by_channel[ch.id]
            if name in FOXGLOVE_FIELDS:
                errors += check_foxglove(name, doc, data, f"{ch.topic} #{msg.sequence}")
            # log_time is simulation time: a window's at its end
            if ch.topic == "/micro/stats" and msg.log_time != round(data["t1_s"] * 1e9):
                errors.append(f"{ch.topic} #{msg.sequence}: log_time {msg.log_time} is not t1 = {data['t1_s']} s")
            if ch.topic in last_log and msg.log_time < last_log[ch.topic]:
                errors.append(f"{ch.topic} #{msg.sequence}: log_time goes back")
            last_log[ch.topic] = msg.log_time
            if ch.topic.endswith("/lifecycle") and data["event"] == "finished":
                finished[data["process"]] = data["published"]
        for topic, s in seqs.items():
            if s != list(range(len(s))):
                errors.append(f"{topic}: sequence numbers not gapless from 0: {s[:10]}...")
        for process, published in finished.items():
            for entry in published:
                got = len(seqs.get(entry["topic"], []))
                # a lifecycle message counts those before itself; itself is recorded too
                want = entry["count"] + (1 if entry["topic"].endswith("/lifecycle") else 0)
                if got != want:
                    errors.append(f"{process} published {want} on {entry['topic']}, recorded {got}")
    if errors:
        print("\n".join(errors[:50]), file=sys.stderr)
        return 1
    print(json.dumps({"channels": {t: len(s) for t, s in sorted(seqs.items())},
                      "finished": sorted(finished)}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
