// Foxglove's own client, FoxgloveClient of @foxglove/ws-protocol, following a live Tether
// run: node client.js ws://HOST:PORT [SECONDS]. It subscribes to every advertised channel,
// decodes the protobuf payloads with the advertised descriptors (protobufjs) and the JSON
// ones as JSON, prints "ready" once it holds a pose, and at the close of the connection
// (the end of the run; at the latest after SECONDS) one JSON line of what it received.
//
// FoxgloveClient.SUPPORTED_SUBPROTOCOL is "foxglove.websocket.v1", which the SDK's server
// refuses (HTTP 400): the socket is opened with the SDK's "foxglove.sdk.v1", the same
// protocol on the wire. Node 20 has no global WebSocket: `ws` is the socket.
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const protobuf = require("protobufjs");
require("protobufjs/ext/descriptor"); // protobuf.Root.fromDescriptor

const url = process.argv[2];
const seconds = Number(process.argv[3] || 120);
const out = { errors: [], channels: [], poses: [], counts: {}, static: [], times: [] };
const ws = new WebSocket(url, ["foxglove.sdk.v1"]);
ws.on("unexpected-response", (_req, res) => {
  out.errors.push(`handshake: HTTP ${res.statusCode}`);
  finish();
});
ws.on("error", (e) => { out.errors.push(String(e.message || e)); finish(); });
const client = new FoxgloveClient({ ws });
const subscriptions = new Map(); // subscription id -> { topic, decode }
let ready = false;

function decoder(channel) {
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (view) => JSON.parse(text.decode(view));
  }
  const type = protobuf.Root.fromDescriptor(Buffer.from(channel.schema, "base64"))
    .lookupType(channel.schemaName);
  return (view) => type.toObject(
    type.decode(new Uint8Array(view.buffer, view.byteOffset, view.byteLength)),
    { longs: String, enums: String, defaults: true });
}

client.on("serverInfo", (info) => (out.serverInfo = info));
client.on("error", (e) => out.errors.push(String(e && e.message ? e.message : e)));
client.on("advertise", (channels) => {
  for (const channel of channels) {
    out.channels.push({ topic: channel.topic, encoding: channel.encoding,
      schemaName: channel.schemaName, schemaEncoding: channel.schemaEncoding,
      schema: channel.schema });
    subscriptions.set(client.subscribe(channel.id),
      { topic: channel.topic, decode: decoder(channel) });
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const { topic, decode } = subscriptions.get(subscriptionId);
  out.counts[topic] = (out.counts[topic] || 0) + 1;
  const msg = decode(data);
  if (topic === "/world/agents/poses") {
    // Doubles print as the shortest text that reads back to the same double.
    out.poses.push([timestamp.toString(), msg.poses.map((p) => [p.position.x, p.position.y,
      p.orientation.z, p.orientation.w])]);
    if (!ready) {
      ready = true;
      process.stdout.write("ready\n");
    }
  } else if (topic === "/world/map/static") {
    out.static.push(msg.entities.map((e) => e.id));
  }
});
client.on("time", ({ timestamp }) => out.times.push(timestamp.toString()));
client.on("close", () => finish());

let done = false;
function finish() {
  if (done) return;
  done = true;
  process.stdout.write(JSON.stringify(out) + "\n");
  try { client.close(); } catch (_) { /* closed already */ }
  setTimeout(() => process.exit(0), 50);
}
setTimeout(finish, seconds * 1000);
