#!/usr/bin/env node
// Checks a riskshare bag and a Foxglove layout with Foxglove's own libraries (the versions
// pinned in package-lock.json):
//
//   node tests/foxglove/check_bag.mjs BAG.mcap docs/foxglove/riskshare.json
//
// - opens the bag with @mcap/core's McapIndexedReader, the reader Foxglove opens an indexed
//   MCAP file with (its McapIndexedIterableSource), zstd chunks through @foxglove/wasm-zstd
//   as Foxglove does; every chunk must have message indexes (Foxglove Studio 1.48's reader
//   refuses one without: "Chunks without message indexes are not currently supported");
// - for every channel: parses its `ros2msg` schema with @foxglove/rosmsg (`parse(text,
//   {ros2: true})`) and decodes every message with @foxglove/rosmsg2-serialization's
//   MessageReader, which must consume the whole message (no trailing bytes);
// - the 3D panel of the layout: every topic it shows is in the bag with a schema the 3D
//   panel subscribes to for markers; every marker's header.frame_id is the panel's display
//   frame (`followTf`); its type and action are ones the 3D panel draws; an added marker is
//   not fully transparent;
// - every Plot path resolves to a number in the bag's messages (and the message has a
//   header stamp when the path plots by `headerStamp`); every RawMessages path resolves to
//   a message.
//
// What the 3D panel accepts, from @foxglove/studio-base 1.48.0 (npm), src/panels/ThreeDeeRender/:
// - ros.js:44-49: MARKER_DATATYPES = visualization_msgs/Marker, MARKER_ARRAY_DATATYPES =
//   visualization_msgs/MarkerArray (and studio_msgs/MarkerArray); addRosDataType (ros.js:78-88)
//   adds each ROS 2 spelling `pkg/msg/Name` too; renderables/Markers.js:84-85 subscribes to them.
// - ros.js:4-25: MarkerType ARROW 0 ... TRIANGLE_LIST 11, MarkerAction ADD/MODIFY 0, DELETE 2,
//   DELETEALL 3; renderables/TopicMarkers.js:45-57 handles those actions (any other: "Invalid
//   marker action"), :166-242 creates a renderable for types 0-11 (any other: "invalid type").
// - Renderer.js:870-900: the coordinate frames are scraped from the messages themselves
//   (header.frame_id, or every markers[i].header.frame_id of an array); Renderer.js:687-695
//   and :1004-1025: the display frame is `followTf` when that frame exists, else nothing is
//   drawn ("Frame ... not found"). So no tf2_msgs/TFMessage is needed when the markers are in
//   the display frame itself; a marker in any other frame needs a transform to it.
//
// Foxglove's message-path parser is not published on npm, so the paths are evaluated here
// for the subset the layout uses: `/topic.field.field[k]` (a topic has no '.').
//
// Prints a JSON summary on stdout; exits 1 with "check_bag: FAILED: ..." naming the topic,
// path or marker on the first failed check, 2 on bad usage.

import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import zstd from "@foxglove/wasm-zstd";
import { open, readFile } from "node:fs/promises";

const MARKER_SCHEMAS = new Set([
  "visualization_msgs/Marker",
  "visualization_msgs/msg/Marker",
]);
const MARKER_ARRAY_SCHEMAS = new Set([
  "visualization_msgs/MarkerArray",
  "visualization_msgs/msg/MarkerArray",
  "studio_msgs/MarkerArray",
  "studio_msgs/msg/MarkerArray",
]);
const TF_SCHEMAS = new Set([
  "tf/tfMessage",
  "tf2_msgs/TFMessage",
  "tf2_msgs/msg/TFMessage",
]);
const MARKER_TYPES = new Set([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]);
const MARKER_ACTIONS = new Set([0, 2, 3]);

function fail(why) {
  console.error(`check_bag: FAILED: ${why}`);
  process.exit(1);
}

async function openBag(path) {
  let fh;
  try {
    fh = await open(path);
  } catch (e) {
    fail(`cannot open bag ${path}: ${e.message}`);
  }
  const size = BigInt((await fh.stat()).size);
  const readable = {
    size: async () => size,
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      await fh.read(buf, 0, buf.length, Number(offset));
      return buf;
    },
  };
  await zstd.isLoaded;
  const decompressHandlers = {
    zstd: (data, decompressedSize) => zstd.decompress(data, Number(decompressedSize)),
  };
  try {
    return await McapIndexedReader.Initialize({ readable, decompressHandlers });
  } catch (e) {
    fail(`${path}: @mcap/core's indexed reader refuses the file: ${e.message}`);
  }
}

/** `/topic.a.b[2]` -> { topic: "/topic", steps: ["a", "b", 2] } */
function parsePath(path) {
  const m = /^(\/[^.[\]]+)((?:\.[A-Za-z_][A-Za-z0-9_]*|\[\d+\])*)$/.exec(path);
  if (!m) return undefined;
  const steps = [];
  for (const s of m[2].matchAll(/\.([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]/g)) {
    steps.push(s[1] !== undefined ? s[1] : Number(s[2]));
  }
  return { topic: m[1], steps };
}

function resolve(message, steps) {
  let v = message;
  for (const s of steps) {
    if (v == undefined) return undefined;
    if (typeof s === "number") {
      if (!(Array.isArray(v) || ArrayBuffer.isView(v))) return undefined;
      v = v[s];
    } else {
      if (typeof v !== "object") return undefined;
      v = v[s];
    }
  }
  return v;
}

async function main() {
  const [bagPath, layoutPath] = process.argv.slice(2);
  if (!bagPath || !layoutPath) {
    console.error("usage: check_bag.mjs BAG.mcap LAYOUT.json");
    process.exit(2);
  }
  let layout;
  try {
    layout = JSON.parse(await readFile(layoutPath, "utf8"));
  } catch (e) {
    fail(`layout ${layoutPath}: ${e.message}`);
  }
  const reader = await openBag(bagPath);
  // @mcap/core 2.2.2 skips a chunk that indexes no channel, but the @mcap/core 1.2.1 that
  // @foxglove/studio-base 1.48.0 bundles (assets/216.da812f6ba03ef5d8b567.js:1490-1492,
  // ChunkCursor) throws "Chunks without message indexes are not currently supported" for
  // every chunk of the played range without a message index: Studio then shows no message.
  for (const [k, c] of reader.chunkIndexes.entries()) {
    if (c.messageIndexLength === 0n) {
      fail(`${bagPath}: chunk ${k} (at byte ${c.chunkStartOffset}, messages ${c.messageStartTime}..${c.messageEndTime} ns) has no message index, which Foxglove Studio's reader refuses`);
    }
  }

  // Every channel's schema, parsed as Foxglove parses a `ros2msg` schema.
  const channels = new Map(); // id -> { topic, schemaName, reader }
  const byTopic = new Map(); // topic -> channel info
  for (const ch of reader.channelsById.values()) {
    const schema = reader.schemasById.get(ch.schemaId);
    if (!schema) fail(`${ch.topic}: channel has no schema (id ${ch.schemaId})`);
    if (schema.encoding !== "ros2msg" || ch.messageEncoding !== "cdr") {
      fail(`${ch.topic}: schema encoding ${schema.encoding} / message encoding ${ch.messageEncoding}, not ros2msg / cdr`);
    }
    let defs;
    try {
      defs = parse(new TextDecoder().decode(schema.data), { ros2: true });
    } catch (e) {
      fail(`${ch.topic}: @foxglove/rosmsg cannot parse the ${schema.name} schema: ${e.message}`);
    }
    const info = { topic: ch.topic, schemaName: schema.name, reader: new MessageReader(defs), messages: [] };
    channels.set(ch.id, info);
    byTopic.set(ch.topic, info);
  }

  // Every message, decoded; kept per topic for the layout's paths.
  let count = 0;
  try {
    for await (const msg of reader.readMessages()) {
      const ch = channels.get(msg.channelId);
      if (!ch) fail(`message on unknown channel ${msg.channelId}`);
      let decoded;
      try {
        decoded = ch.reader.readMessage(msg.data);
      } catch (e) {
        fail(`${ch.topic}: message ${msg.sequence} at ${msg.logTime} ns does not decode as ${ch.schemaName}: ${e.message}`);
      }
      if (ch.reader.lastReadHadTrailingBytes()) {
        fail(`${ch.topic}: message ${msg.sequence} at ${msg.logTime} ns has ${msg.data.byteLength - ch.reader.lastReadByteLength()} bytes past its ${ch.schemaName}`);
      }
      ch.messages.push(decoded);
      count += 1;
    }
  } catch (e) {
    fail(`${bagPath}: reading the messages with @mcap/core's indexed reader: ${e.message}`);
  }
  if (count === 0) fail(`${bagPath}: no messages`);

  const panels = Object.entries(layout.configById ?? {});
  if (panels.length === 0) fail(`${layoutPath}: no panels (configById)`);
  const summary = { bag: bagPath, channels: channels.size, messages: count, markers: 0, tf_topics: [], panels: {} };
  const tfTopics = [...byTopic.values()].filter((c) => TF_SCHEMAS.has(c.schemaName));
  summary.tf_topics = tfTopics.map((c) => c.topic);

  for (const [id, config] of panels) {
    const kind = id.split("!")[0];
    if (kind === "3D") {
      const frame = config.followTf;
      if (typeof frame !== "string" || frame === "") fail(`${id}: no display frame (followTf)`);
      // The frames the renderer knows: those its messages name (Renderer.js:870-900) and,
      // with TF in the bag, the TF frames (parents and children).
      const tfFrames = new Set();
      for (const c of tfTopics) {
        for (const m of c.messages) {
          for (const t of m.transforms ?? []) {
            tfFrames.add(t.header.frame_id.replace(/^\//, ""));
            tfFrames.add(t.child_frame_id.replace(/^\//, ""));
          }
        }
      }
      const topics = Object.entries(config.topics ?? {}).filter(([, t]) => t?.visible !== false);
      if (topics.length === 0) fail(`${id}: shows no topic`);
      for (const [topic] of topics) {
        const ch = byTopic.get(topic);
        if (!ch) fail(`${id}: topic ${topic} is not in the bag`);
        const isArray = MARKER_ARRAY_SCHEMAS.has(ch.schemaName);
        if (!isArray && !MARKER_SCHEMAS.has(ch.schemaName)) {
          fail(`${id}: topic ${topic} has schema ${ch.schemaName}, not a marker schema the 3D panel subscribes to`);
        }
        if (ch.messages.length === 0) fail(`${id}: topic ${topic} has no messages`);
        let drawn = 0;
        for (const m of ch.messages) {
          for (const marker of isArray ? m.markers : [m]) {
            const name = `${topic} marker ns=${JSON.stringify(marker.ns)} id=${marker.id}`;
            const f = marker.header.frame_id.replace(/^\//, "");
            if (f !== frame && !(tfFrames.has(f) && tfFrames.has(frame))) {
              fail(`${name}: frame_id ${JSON.stringify(marker.header.frame_id)} is not the 3D panel's display frame ${JSON.stringify(frame)}, and no TF in the bag names both`);
            }
            if (!MARKER_TYPES.has(marker.type)) fail(`${name}: type ${marker.type} is not one the 3D panel draws`);
            if (!MARKER_ACTIONS.has(marker.action)) fail(`${name}: action ${marker.action} is not one the 3D panel handles`);
            if (marker.action === 0) {
              if (!(marker.color.a > 0) && !(marker.colors?.length > 0)) fail(`${name}: added fully transparent`);
              drawn += 1;
            }
            summary.markers += 1;
          }
        }
        if (drawn === 0) fail(`${id}: topic ${topic} adds no marker`);
      }
      summary.panels[id] = { frame, topics: topics.map(([t]) => t), tf_frames: [...tfFrames] };
    } else if (kind === "Plot") {
      const paths = (config.paths ?? []).filter((p) => p.enabled !== false);
      if (paths.length === 0) fail(`${id}: plots no path`);
      for (const p of paths) {
        const parsed = parsePath(p.value);
        if (!parsed) fail(`${id}: path ${p.value} is not of the form /topic.field[k]`);
        const ch = byTopic.get(parsed.topic);
        if (!ch) fail(`${id}: path ${p.value}: topic ${parsed.topic} is not in the bag`);
        let numbers = 0;
        for (const m of ch.messages) {
          const v = resolve(m, parsed.steps);
          if (typeof v === "number" && Number.isFinite(v)) {
            numbers += 1;
            if (p.timestampMethod === "headerStamp" && typeof m.header?.stamp?.sec !== "number") {
              fail(`${id}: path ${p.value} plots by headerStamp but a ${ch.schemaName} has no header.stamp`);
            }
          } else if (v !== undefined) {
            fail(`${id}: path ${p.value} resolves to ${typeof v}, not a number`);
          }
        }
        if (numbers === 0) fail(`${id}: path ${p.value} resolves to no number in ${ch.messages.length} messages of ${parsed.topic}`);
        (summary.panels[id] ??= {})[p.value] = `${numbers}/${ch.messages.length}`;
      }
    } else if (kind === "RawMessages") {
      const parsed = parsePath(config.topicPath ?? "");
      if (!parsed) fail(`${id}: path ${config.topicPath} is not of the form /topic.field[k]`);
      const ch = byTopic.get(parsed.topic);
      if (!ch) fail(`${id}: path ${config.topicPath}: topic ${parsed.topic} is not in the bag`);
      const found = ch.messages.filter((m) => {
        const v = resolve(m, parsed.steps);
        return v !== undefined && v !== null && typeof v === "object";
      }).length;
      if (found === 0) fail(`${id}: path ${config.topicPath} resolves to no message`);
      summary.panels[id] = { [config.topicPath]: `${found}/${ch.messages.length}` };
    } else {
      fail(`${id}: panel kind ${kind} is not checked here`);
    }
  }
  console.log(JSON.stringify(summary));
}

await main();
