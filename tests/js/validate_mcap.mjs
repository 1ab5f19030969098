#!/usr/bin/env node
// Independent check of an MCAP file with the official TypeScript reader (@mcap/core).
//
// usage: node validate_mcap.mjs FILE...
//
// 1. McapIndexedReader: footer, summary (summary CRC), statistics, metadata, then every message
//    through the chunk indexes (chunk CRCs), checking log-time order.
// 2. McapStreamReader over the whole file: every record in file order (chunk CRCs again), and
//    the data-section CRC from the DataEnd record, computed here.
// 3. The two message counts per topic must agree with each other and with the statistics.
// 4. Channels with message encoding "json" (the Foxglove export): the channel has a schema with
//    encoding "jsonschema" whose data is a JSON schema titled with the schema's name; every
//    message is UTF-8 JSON, an object holding every top-level field the schema requires.
//
// Prints one JSON line per file on stdout: {"ok": true, "file": ..., ...counts...} or
// {"ok": false, "file": ..., "error": "..."}; exit 1 if any file failed.
// Install: npm ci --prefix tests/js

import { open, readFile } from "node:fs/promises";
import zlib from "node:zlib";

import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import lz4 from "@foxglove/wasm-lz4";
import zstd from "@foxglove/wasm-zstd";

// The same wasm codecs @mcap/support loads, without its protobuf dependencies.
async function decompressHandlers() {
  await Promise.all([zstd.isLoaded, lz4.isLoaded]);
  return {
    zstd: (buf, size) => new Uint8Array(zstd.decompress(buf, Number(size))),
    lz4: (buf, size) => new Uint8Array(lz4(buf, Number(size))),
  };
}

function fileReadable(fh, size) {
  return {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const n = Number(length);
      const buf = new Uint8Array(n);
      const { bytesRead } = await fh.read(buf, 0, n, Number(offset));
      if (bytesRead !== n) throw new Error(`short read at ${offset}: ${bytesRead} of ${n} bytes`);
      return buf;
    },
  };
}

function increment(map, key, by = 1) {
  map[key] = (map[key] ?? 0) + by;
}

// Check one message of a JSON channel (section 4); the parsed schema is cached per schema id.
function checkJsonMessage(reader, channel, data, schemaCache) {
  if (channel.schemaId === 0) throw new Error(`json channel ${channel.topic} has no schema`);
  let parsed = schemaCache.get(channel.schemaId);
  if (!parsed) {
    const schema = reader.schemasById.get(channel.schemaId);
    if (!schema) throw new Error(`json channel ${channel.topic}: unknown schema ${channel.schemaId}`);
    if (schema.encoding !== "jsonschema") {
      throw new Error(`json channel ${channel.topic}: schema encoding ${schema.encoding}, not jsonschema`);
    }
    const body = JSON.parse(new TextDecoder("utf-8", { fatal: true }).decode(schema.data));
    if (body.title !== schema.name) throw new Error(`schema ${schema.name} is titled ${body.title}`);
    parsed = { name: schema.name, required: body.required ?? [] };
    schemaCache.set(channel.schemaId, parsed);
  }
  const msg = JSON.parse(new TextDecoder("utf-8", { fatal: true }).decode(data));
  if (msg === null || typeof msg !== "object" || Array.isArray(msg)) {
    throw new Error(`${channel.topic}: message is not a JSON object`);
  }
  for (const key of parsed.required) {
    if (!(key in msg)) throw new Error(`${channel.topic}: message lacks required field ${key} of ${parsed.name}`);
  }
  return parsed.name;
}

function sameCounts(a, b) {
  const keys = new Set([...Object.keys(a), ...Object.keys(b)]);
  for (const k of keys) if ((a[k] ?? 0) !== (b[k] ?? 0)) return false;
  return true;
}

async function validate(path) {
  const handlers = await decompressHandlers();
  const bytes = await readFile(path);

  // -- 1. indexed read ---------------------------------------------------------------------------
  const fh = await open(path, "r");
  let indexed;
  const topics = {};
  let messageCount = 0;
  const metadata = {};
  const json = { messages: 0, schemas: {} };
  const schemaCache = new Map();
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: fileReadable(fh, bytes.byteLength),
      decompressHandlers: handlers,
    });
    let last = -1n;
    for await (const msg of reader.readMessages({ validateCrcs: true })) {
      if (msg.logTime < last) throw new Error(`messages out of log-time order at ${msg.logTime}`);
      last = msg.logTime;
      const channel = reader.channelsById.get(msg.channelId);
      if (!channel) throw new Error(`message on unknown channel ${msg.channelId}`);
      increment(topics, channel.topic);
      messageCount++;
      if (channel.messageEncoding === "json") {
        json.schemas[channel.topic] = checkJsonMessage(reader, channel, msg.data, schemaCache);
        json.messages++;
      }
    }
    for await (const m of reader.readMetadata()) {
      metadata[m.name] = { ...(metadata[m.name] ?? {}), ...Object.fromEntries(m.metadata) };
    }
    const stats = reader.statistics;
    if (stats) {
      if (stats.messageCount !== BigInt(messageCount)) {
        throw new Error(`statistics say ${stats.messageCount} messages, read ${messageCount}`);
      }
      const byTopic = {};
      for (const [id, n] of stats.channelMessageCounts) {
        increment(byTopic, reader.channelsById.get(id)?.topic ?? `#${id}`, Number(n));
      }
      if (!sameCounts(byTopic, topics)) throw new Error("statistics per-channel counts differ from messages read");
    }
    const compression = {};
    for (const ci of reader.chunkIndexes) increment(compression, ci.compression || "none");
    indexed = {
      library: reader.header.library,
      profile: reader.header.profile,
      chunkCount: reader.chunkIndexes.length,
      channelCount: reader.channelsById.size,
      compression,
      dataEndOffset: reader.dataEndOffset,
      dataSectionCrc: reader.dataSectionCrc,
      hasStatistics: stats !== undefined,
    };
  } finally {
    await fh.close();
  }

  // -- 2. stream read of every record --------------------------------------------------------------
  const stream = new McapStreamReader({ decompressHandlers: handlers, validateCrcs: true });
  stream.append(bytes);
  const streamTopics = {};
  const channels = new Map();
  let streamMessages = 0;
  for (let rec; (rec = stream.nextRecord()); ) {
    if (rec.type === "Channel") channels.set(rec.id, rec);
    else if (rec.type === "Message") {
      const channel = channels.get(rec.channelId);
      if (!channel) throw new Error(`stream: message before its channel (${rec.channelId})`);
      increment(streamTopics, channel.topic);
      streamMessages++;
    }
  }
  if (!stream.done()) throw new Error(`stream reader did not reach the footer (${stream.bytesRemaining()} bytes left)`);
  if (streamMessages !== messageCount || !sameCounts(streamTopics, topics)) {
    throw new Error(`stream read ${streamMessages} messages, indexed read ${messageCount}`);
  }

  // -- 3. data-section CRC: every byte before the DataEnd record ----------------------------------
  let dataSectionCrc = "absent";
  if (indexed.dataSectionCrc !== undefined) {
    if (typeof zlib.crc32 !== "function") dataSectionCrc = "unchecked (node without zlib.crc32)";
    else {
      const crc = zlib.crc32(bytes.subarray(0, Number(indexed.dataEndOffset)));
      if (crc !== indexed.dataSectionCrc) {
        throw new Error(`data section CRC ${crc} != ${indexed.dataSectionCrc} in DataEnd`);
      }
      dataSectionCrc = "ok";
    }
  }

  return {
    ok: true,
    file: path,
    library: indexed.library,
    profile: indexed.profile,
    messageCount,
    channelCount: indexed.channelCount,
    chunkCount: indexed.chunkCount,
    compression: indexed.compression,
    statistics: indexed.hasStatistics,
    dataSectionCrc,
    topics,
    metadata,
    json,
  };
}

const paths = process.argv.slice(2);
if (paths.length === 0) {
  console.log(JSON.stringify({ ok: false, error: "usage: node validate_mcap.mjs FILE..." }));
  process.exit(2);
}
let failed = 0;
for (const path of paths) {
  try {
    console.log(JSON.stringify(await validate(path)));
  } catch (e) {
    failed++;
    console.log(JSON.stringify({ ok: false, file: path, error: String(e?.message ?? e) }));
  }
}
process.exit(failed ? 1 : 0);
