// Read MCAP run logs as Foxglove does: @mcap/core's indexed reader (its stream reader for a file without a
// footer), chunks decompressed by @foxglove/wasm-zstd / wasm-lz4, CDR decoded from the ros2msg schemas by
// @foxglove/rosmsg2-serialization. Prints one JSON line per file: reader, message counts per topic, first and
// last log time (ns, as strings), the sum of /plant t and of /can data bytes.
//   npm install --prefix tools/mcap_js_check && node tools/mcap_js_check/check.js LOG.mcap [...]
"use strict";
const fs = require("node:fs/promises");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const zstd = require("@foxglove/wasm-zstd");
const lz4 = require("@foxglove/wasm-lz4");

const decompressHandlers = {
  zstd: (data, size) => zstd.decompress(data, Number(size)),
  lz4: (data, size) => lz4(data, Number(size)),
};

function tally(out, readers, channel, schema, message) {
  let reader = readers.get(channel.id);
  if (!reader) {
    reader = new MessageReader(parse(new TextDecoder().decode(schema.data), { ros2: true }));
    readers.set(channel.id, reader);
  }
  const m = reader.readMessage(message.data);
  out.counts[channel.topic] = (out.counts[channel.topic] ?? 0) + 1;
  const t = message.logTime;
  if (out.first === undefined || t < out.first) out.first = t;
  if (out.last === undefined || t > out.last) out.last = t;
  if (channel.topic === "/plant") out.plant_t_sum += m.t;
  if (channel.topic === "/can") out.can_byte_sum += m.data.reduce((a, b) => a + b, 0);
}

async function check(path) {
  await zstd.isLoaded;
  await lz4.isLoaded;
  const out = { file: path, reader: "indexed", counts: {}, plant_t_sum: 0, can_byte_sum: 0 };
  const readers = new Map();
  const handle = await fs.open(path, "r");
  try {
    let indexed;
    try {
      indexed = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle), decompressHandlers });
    } catch (err) {
      out.reader = "stream";
      out.indexed_error = String(err.message ?? err);
    }
    if (indexed) {
      out.compression = [...new Set(indexed.chunkIndexes.map((c) => c.compression))];
      for await (const message of indexed.readMessages()) {
        const channel = indexed.channelsById.get(message.channelId);
        tally(out, readers, channel, indexed.schemasById.get(channel.schemaId), message);
      }
    } else {
      const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
      stream.append(await fs.readFile(path));
      const schemas = new Map();
      const channels = new Map();
      for (let rec; (rec = stream.nextRecord()); ) {
        if (rec.type === "Schema") schemas.set(rec.id, rec);
        else if (rec.type === "Channel") channels.set(rec.id, rec);
        else if (rec.type === "Message") {
          const channel = channels.get(rec.channelId);
          tally(out, readers, channel, schemas.get(channel.schemaId), rec);
        }
      }
    }
  } finally {
    await handle.close();
  }
  out.first = String(out.first);
  out.last = String(out.last);
  return out;
}

(async () => {
  for (const path of process.argv.slice(2)) {
    try {
      console.log(JSON.stringify(await check(path)));
    } catch (err) {
      console.log(JSON.stringify({ file: path, error: String(err.stack ?? err) }));
    }
  }
})();
