// Foxglove's own TypeScript MCAP reader (@mcap/core, with @mcap/support's zstd) on a
// softarm recording: every message through the indexed reader with CRCs checked, and
// each camera message decoded with protobufjs from the schema's FileDescriptorSet, as
// Foxglove does. Prints one JSON object for the Python test to compare.
// usage: node foxglove_read.mjs RUN.mcap
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { loadDecompressHandlers, protobufFromDescriptor } from "@mcap/support";
import descriptor from "protobufjs/ext/descriptor/index.js";

const handle = await open(process.argv[2], "r");
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, size) => {
    const buf = new Uint8Array(Number(size));
    await handle.read(buf, 0, Number(size), Number(offset));
    return buf;
  },
};
const reader = await McapIndexedReader.Initialize({
  readable, decompressHandlers: await loadDecompressHandlers(),
});
const types = new Map(); // channel id -> protobufjs type
const out = { topics: {}, metadata: [], attachments: [] };
for (const [id, ch] of reader.channelsById) {
  const schema = reader.schemasById.get(ch.schemaId);
  out.topics[ch.topic] = {
    count: 0, schema: schema?.name ?? null, schema_encoding: schema?.encoding ?? null,
    message_encoding: ch.messageEncoding, metadata: Object.fromEntries(ch.metadata),
  };
  if (schema?.encoding === "protobuf") {
    const root = protobufFromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
    const type = root.lookupType(schema.name);
    types.set(id, type);
    out.topics[ch.topic].fields = type.fieldsArray.map((f) => `${f.name}:${f.type}`);
  }
}
for await (const msg of reader.readMessages({ validateCrcs: true })) {
  const ch = reader.channelsById.get(msg.channelId);
  const t = out.topics[ch.topic];
  t.count += 1;
  const type = types.get(msg.channelId);
  if (type) {
    const m = type.toObject(type.decode(msg.data), { longs: String });
    const stamp = BigInt(m.timestamp.seconds) * 1000000000n + BigInt(m.timestamp.nanos ?? 0);
    t.formats = [...new Set([...(t.formats ?? []), m.format])];
    t.frame_ids = [...new Set([...(t.frame_ids ?? []), m.frame_id ?? m.frameId])];
    t.stamp_is_log_time = (t.stamp_is_log_time ?? true) && stamp === msg.logTime;
    t.data_bytes = (t.data_bytes ?? 0) + m.data.length;
    const d = m.data;
    const annexB = d[0] === 0 && d[1] === 0 && (d[2] === 1 || (d[2] === 0 && d[3] === 1));
    t.annex_b = (t.annex_b ?? 0) + (annexB ? 1 : 0);
  } else if (ch.messageEncoding === "json") {
    JSON.parse(new TextDecoder().decode(msg.data));
  }
}
for await (const md of reader.readMetadata()) out.metadata.push(md.name);
for await (const a of reader.readAttachments()) out.attachments.push(a.name);
await handle.close();
console.log(JSON.stringify(out));
