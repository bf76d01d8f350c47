// Reads recordings as Foxglove and Lichtblick do, through @mcap/core's
// McapIndexedReader, and prints one JSON line per file:
//   {file, start_ns, end_ns, first_ns, last_ns, channels: {topic: count},
//    declared: [topic], undecoded}
// start/end are the file's time span as the apps' indexed source takes it
// (the earliest chunk start, the latest chunk end); first/last are its
// messages' log times, every message read and its JSON payload parsed.
//
//   node tests/js/check_index.mjs FILE.mcap...
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";

async function readable(path) {
  const fh = await open(path, "r");
  const { size } = await fh.stat();
  return {
    fh,
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      await fh.read(buf, 0, buf.length, Number(offset));
      return buf;
    },
  };
}

const decompressHandlers = {
  zstd: (data, size) => decompress(data, new Uint8Array(Number(size))),
};

for (const file of process.argv.slice(2)) {
  const r = await readable(file);
  const reader = await McapIndexedReader.Initialize({ readable: r, decompressHandlers });
  let start, end;
  for (const c of reader.chunkIndexes) {
    if (start === undefined || c.messageStartTime < start) start = c.messageStartTime;
    if (end === undefined || c.messageEndTime > end) end = c.messageEndTime;
  }
  let first, last;
  let undecoded = 0;
  const channels = {};
  const text = new TextDecoder();
  for await (const m of reader.readMessages()) {
    if (first === undefined || m.logTime < first) first = m.logTime;
    if (last === undefined || m.logTime > last) last = m.logTime;
    const ch = reader.channelsById.get(m.channelId);
    channels[ch.topic] = (channels[ch.topic] ?? 0) + 1;
    try {
      JSON.parse(text.decode(m.data));
    } catch {
      undecoded += 1;
    }
  }
  await r.fh.close();
  const s = (x) => (x === undefined ? null : x.toString());
  console.log(
    JSON.stringify({
      file,
      start_ns: s(start),
      end_ns: s(end),
      first_ns: s(first),
      last_ns: s(last),
      channels,
      declared: [...reader.channelsById.values()].map((c) => c.topic).sort(),
      undecoded,
    }),
  );
}
