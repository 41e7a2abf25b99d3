// The Foxglove WebSocket protocol's reference client (@foxglove/ws-protocol's FoxgloveClient,
// as Lichtblick uses it) against a live view, for tests/test_live_view.py.
//
//   node foxglove_client.mjs URL TOPICS [SECONDS [PROTOCOL]]
//
// Connects offering only PROTOCOL (default "foxglove.websocket.v1", the client's
// FoxgloveClient.SUPPORTED_SUBPROTOCOL; "foxglove.sdk.v1" is the protocol's newer name),
// subscribes to every advertised channel whose topic is in the comma list TOPICS, and prints one
// JSON object when each of them has had a message (or at the time limit, default 30 s): the
// subprotocol the server chose, its serverInfo, the advertised channels, and by topic the first
// message's log time [ns, as a string] and its JSON body. Exit 0 when every topic had one, 1 on
// the time limit, 2 when the connection failed.
import WebSocket from "ws";
import protocol from "@foxglove/ws-protocol"; // a CommonJS package: its default export

const { FoxgloveClient } = protocol;

const [url, topicList, seconds = "30", name = FoxgloveClient.SUPPORTED_SUBPROTOCOL] = process.argv.slice(2);
const wanted = new Set(topicList.split(",").filter((topic) => topic));
const ws = new WebSocket(url, [name]);
const client = new FoxgloveClient({ ws });
const report = { protocol: null, serverInfo: null, channels: [], messages: {} };
const topicOf = new Map(); // subscription id -> topic
const decoder = new TextDecoder();

function finish(code) {
  process.stdout.write(JSON.stringify(report) + "\n");
  client.close();
  process.exit(code);
}

const limit = setTimeout(() => finish(1), Number(seconds) * 1000);
client.on("open", () => {
  report.protocol = ws.protocol;
});
client.on("error", (error) => {
  report.error = String(error && error.message ? error.message : error);
  clearTimeout(limit);
  finish(2);
});
client.on("serverInfo", (info) => {
  report.serverInfo = info;
});
client.on("advertise", (channels) => {
  for (const channel of channels) {
    report.channels.push(channel);
    if (wanted.has(channel.topic)) {
      topicOf.set(client.subscribe(channel.id), channel.topic);
    }
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const topic = topicOf.get(subscriptionId);
  if (topic === undefined || topic in report.messages) {
    return;
  }
  const body = decoder.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  report.messages[topic] = { logTime: String(timestamp), message: JSON.parse(body) };
  if ([...wanted].every((name) => name in report.messages)) {
    clearTimeout(limit);
    finish(0);
  }
});
