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
            out += foxglove_violations(v, here)
    elif isinstance(schema, list):
        for i, v in enumerate(schema):
            out += foxglove_violations(v, f"{at}/{i}")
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
        seqs = defaultdict(list)
        last_log = {}
        finished = {}
        for _, ch, msg in reader.iter_messages(log_time_order=False):
            data = json.loads(msg.data)
            for e in validators[ch.id].iter_errors(data):
                errors.append(f"{ch.topic} #{msg.sequence}: {e.message}")
            seqs[ch.topic].append(msg.sequence)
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
