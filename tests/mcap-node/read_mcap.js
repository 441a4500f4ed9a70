// read_mcap.js FILE — print every message and metadata record of an MCAP file as JSON lines,
// read with @mcap/core (the MCAP project's TypeScript reader), independently of the Python
// `mcap` package that tauctl writes with. Used by tests/host/test_mcap_export.py.
"use strict";
const fs = require("node:fs/promises");
const { McapIndexedReader } = require("@mcap/core");
const fzstd = require("fzstd");

async function main() {
  const handle = await fs.open(process.argv[2], "r");
  const stat = await handle.stat();
  const readable = {
    size: async () => BigInt(stat.size),
    read: async (offset, size) => {
      const buf = Buffer.alloc(Number(size));
      await handle.read(buf, 0, Number(size), Number(offset));
      return buf;
    },
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: { zstd: (buf, size) => fzstd.decompress(buf, new Uint8Array(Number(size))) },
  });
  const out = [];
  for await (const m of reader.readMessages()) {
    const ch = reader.channelsById.get(m.channelId);
    const schema = ch.schemaId ? reader.schemasById.get(ch.schemaId) : undefined;
    out.push(JSON.stringify({
      kind: "message", topic: ch.topic, encoding: ch.messageEncoding,
      schema: schema ? schema.name : null, schema_encoding: schema ? schema.encoding : null,
      log_time: m.logTime.toString(), publish_time: m.publishTime.toString(),
      sequence: m.sequence, data: Buffer.from(m.data).toString("base64"),
    }));
  }
  for await (const md of reader.readMetadata()) {
    out.push(JSON.stringify({ kind: "metadata", name: md.name,
                              metadata: Object.fromEntries(md.metadata) }));
  }
  const stats = reader.statistics;
  out.push(JSON.stringify({ kind: "statistics",
                            message_count: stats ? stats.messageCount.toString() : null }));
  process.stdout.write(out.join("\n") + "\n");
  await handle.close();
}

main().catch((err) => {
  process.stderr.write(`read_mcap: ${err && err.stack ? err.stack : err}\n`);
  process.exit(1);
});
