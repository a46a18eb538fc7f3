// Reads MCAP files with @mcap/core's McapIndexedReader, the reader Foxglove and Lichtblick
// open files with, and prints what it found as JSON (for tests/test_mcap_interop.py).
//
// usage: node read_mcap.mjs NODE_DIR FILE...
//   NODE_DIR is the folder `npm ci` installed tests/interop/package.json into (the Makefile's
//   .venv/node); modules are resolved from there, so this script needs no node_modules of
//   its own. Per file: messages per topic through readMessages(), the Statistics record's
//   counts per topic, metadata and attachment names, and whether log times were in order.
//   Any error (the reader refusing the file) ends the script with exit code 1.
import { createRequire } from "node:module";
import { open } from "node:fs/promises";
import path from "node:path";

const [nodeDir, ...files] = process.argv.slice(2);
const require = createRequire(path.join(path.resolve(nodeDir), "package.json"));
const { McapIndexedReader } = require("@mcap/core");
const zstd = require("@foxglove/wasm-zstd");

async function readFile(file) {
  const handle = await open(file, "r");
  try {
    const size = BigInt((await handle.stat()).size);
    const readable = {
      size: async () => size,
      read: async (offset, length) => {
        const buf = new Uint8Array(Number(length));
        const { bytesRead } = await handle.read(buf, 0, buf.length, Number(offset));
        if (bytesRead !== buf.length) throw new Error(`short read at ${offset}`);
        return buf;
      },
    };
    const reader = await McapIndexedReader.Initialize({
      readable,
      decompressHandlers: { zstd: (data, size) => zstd.decompress(data, Number(size)) },
    });
    const topics = new Map([...reader.channelsById].map(([id, ch]) => [id, ch.topic]));
    const messages = {};
    let last = -1n;
    let inOrder = true;
    for await (const m of reader.readMessages({ validateCrcs: true })) {
      const topic = topics.get(m.channelId);
      messages[topic] = (messages[topic] ?? 0) + 1;
      if (m.logTime < last) inOrder = false;
      last = m.logTime;
    }
    const statistics = {};
    for (const [id, n] of reader.statistics?.channelMessageCounts ?? []) {
      statistics[topics.get(id)] = Number(n);
    }
    const metadata = [];
    for await (const m of reader.readMetadata()) metadata.push(m.name);
    const attachments = [];
    for await (const a of reader.readAttachments()) attachments.push(a.name);
    return {
      messages,
      statistics,
      chunks: reader.chunkIndexes.length,
      metadata,
      attachments,
      in_order: inOrder,
    };
  } finally {
    await handle.close();
  }
}

await zstd.isLoaded;
const out = {};
for (const file of files) out[file] = await readFile(file);
process.stdout.write(JSON.stringify(out) + "\n");
