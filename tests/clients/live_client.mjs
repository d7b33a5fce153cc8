// A live viewer for the tests, built on Foxglove's own client library (`@foxglove/ws-protocol`'s
// FoxgloveClient over the `ws` WebSocket): connects to a resmon run's scene server, subscribes to
// channels by topic, decodes each message from the schema the server advertised (protobuf from its
// FileDescriptorSet with protobufjs, or JSON) and writes what it got as JSON.
//
// Usage: node live_client.mjs URL OUT.json MODE TOPIC[,TOPIC...] [COUNT]
//   MODE collect: keep the first COUNT (default 20) messages of each topic, then close.
//   MODE drain:   decode every message until the server closes; OUT.json counts them per topic.
//   MODE stall:   subscribe to the topics, then stop reading from the socket (a frozen viewer)
//                 until the server closes the connection; OUT.json says it was subscribed.
// Retries the connection for 60 s (the run may not be serving yet).

import wsProtocol from "@foxglove/ws-protocol";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";
import { writeFileSync } from "node:fs";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const SUBPROTOCOL = "foxglove.sdk.v1";

const [url, outPath, mode, topicList, countArg] = process.argv.slice(2);
const wanted = new Set(topicList.split(","));
const count = Number(countArg ?? 20);
const deadline = Date.now() + 60_000;

const cpuUs = () => {
  const c = process.cpuUsage();
  return c.user + c.system;
};

function decoderFor(channel) {
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (bytes) => JSON.parse(text.decode(bytes));
  }
  if (channel.encoding !== "protobuf") throw new Error(`${channel.topic}: unexpected encoding ${channel.encoding}`);
  const set = descriptor.FileDescriptorSet.decode(Buffer.from(channel.schema, "base64"));
  const type = protobuf.Root.fromDescriptor(set).lookupType(channel.schemaName);
  const decode = (bytes) => type.toObject(type.decode(bytes), { longs: Number, enums: Number, defaults: true });
  // protobufjs generates a type's decoder on its first use: do it now, while subscribing, as a
  // viewer parses a channel's schema when it is advertised, not at its first message.
  decode(new Uint8Array(0));
  return decode;
}

function connect() {
  // The Foxglove SDK's server speaks protocol v1 under the subprotocol name `foxglove.sdk.v1`
  // (ws-protocol's `foxglove.websocket.v1` is the same protocol under its former name, which
  // the SDK no longer accepts); FoxgloveClient leaves the choice to the WebSocket.
  const ws = new WebSocket(url, [SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  const subs = new Map();
  const got = {};
  const counts = {};
  let advertised = [];
  let done = false;
  // When the viewer got the channels and its first message (ms since the wall-clock epoch), its
  // CPU time then (µs), and the first message's log time (simulated time: which tick it saw first).
  const timing = {};
  const finish = (extra = {}) => {
    if (done) return;
    done = true;
    writeFileSync(outPath, JSON.stringify({ mode, advertised, messages: got, counts, timing, cpu_us: cpuUs(), ...extra }));
    client.close();
    process.exit(0);
  };
  client.on("error", () => {});
  client.on("close", () => {
    if (done) return;
    if (subs.size === 0 && Date.now() < deadline) {
      setTimeout(connect, 50);
    } else {
      finish({ closed_by_server: true });
    }
  });
  client.on("advertise", (channels) => {
    timing.advertised_ms ??= Date.now();
    timing.advertised_cpu_us ??= cpuUs();
    advertised = advertised.concat(channels.map((c) => ({ topic: c.topic, encoding: c.encoding, schemaName: c.schemaName })));
    for (const c of channels) {
      if (!wanted.has(c.topic)) continue;
      const id = client.subscribe(c.id);
      subs.set(id, { topic: c.topic, decode: decoderFor(c) });
      got[c.topic] = [];
    }
    timing.subscribed_ms = Date.now();
    if (mode === "stall" && subs.size > 0) {
      // Frozen: the kernel's receive buffer fills, then the server's send buffer and queue.
      ws._socket.pause();
      writeFileSync(outPath, JSON.stringify({ mode, advertised, subscribed: [...subs.values()].map((s) => s.topic) }));
    }
  });
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    const sub = subs.get(subscriptionId);
    if (!sub) return;
    timing.first_message_ms ??= Date.now();
    timing.first_message_cpu_us ??= cpuUs();
    timing.first_log_time_ns ??= Number(timestamp);
    if (mode === "drain") {
      sub.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
      counts[sub.topic] = (counts[sub.topic] ?? 0) + 1;
      return;
    }
    if (mode !== "collect") return;
    const list = got[sub.topic];
    if (list.length < count) {
      const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
      list.push({ log_time_ns: Number(timestamp), message: sub.decode(bytes) });
    }
    if ([...wanted].every((t) => (got[t]?.length ?? 0) >= count)) finish();
  });
}

connect();
setTimeout(() => {
  console.error(`no connection to ${url} within 60 s`);
  process.exit(2);
}, 60_000 + 120_000).unref();
