// ROS 2 CDR (XCDR1) on the wire, checked with an encoder/decoder that is not
// ccr's: Foxglove's @foxglove/rosmsg2-serialization with the ROS 2 Humble
// message definitions of @foxglove/rosmsg-msgs-common (versions pinned by
// package-lock.json; each allows Debian 12's nodejs 18 in its `engines`).
// Used by tests/dds/ros2_wire_test.cpp:
//
//   node ros2_wire.js encode TYPE MESSAGE.json OUT.bin
//       writes the CDR bytes (4-byte encapsulation header first) of the message
//   node ros2_wire.js check TYPE IN.bin EXPECTED.json
//       decodes IN.bin, compares it with EXPECTED.json (every field given there;
//       numbers within 1e-12), and checks that encoding the decoded message
//       gives IN.bin byte for byte (Cyclone may pad the end to 4 bytes).
//       Exit 0 when all holds; else 1 with the first difference on stderr.
//   node ros2_wire.js tf-compose FIXED CHILD IN.bin...
//       decodes each IN.bin as a tf2_msgs/TFMessage (the static and the
//       dynamic ones), and composes CHILD's transform in FIXED through the
//       tree they make (each frame's parent is the header's frame_id);
//       prints {"translation":[x,y,z],"rotation_xyzw":[x,y,z,w],"hops":n}.
"use strict";
const fs = require("fs");
const { MessageReader, MessageWriter } = require("@foxglove/rosmsg2-serialization");
const { ros2humble } = require("@foxglove/rosmsg-msgs-common");

function definitions(root) {
  const out = [];
  const seen = new Set();
  const add = (type) => {
    if (seen.has(type)) return;
    seen.add(type);
    const d = ros2humble[type];
    if (!d) throw new Error(`unknown ROS 2 type ${type}`);
    out.push(d);
    for (const f of d.definitions) if (f.isComplex) add(f.type);
  };
  add(root);
  return out;
}

// The decoder reads ROS 2's builtin_interfaces/Time as its primitive `time`
// and names the second field `nsec` (ROS 1's name); the wire layout is ROS 2's
// (int32 sec, uint32 nanosec), so the decoded stamp is given ROS 2's field name
// (the encoder takes either).
function plain(value) {
  if (ArrayBuffer.isView(value)) return Array.from(value);
  if (Array.isArray(value)) return value.map(plain);
  if (value && typeof value === "object") {
    const keys = Object.keys(value);
    if (keys.length === 2 && "sec" in value && "nsec" in value) return { sec: value.sec, nanosec: value.nsec };
    const o = {};
    for (const [k, v] of Object.entries(value)) o[k] = plain(v);
    return o;
  }
  return value;
}

function compare(expected, actual, path) {
  if (typeof expected === "number") {
    if (typeof actual !== "number" || !(Math.abs(expected - actual) <= 1e-12))
      throw new Error(`${path}: expected ${expected}, got ${actual}`);
  } else if (Array.isArray(expected)) {
    if (!Array.isArray(actual) || actual.length !== expected.length)
      throw new Error(`${path}: expected ${expected.length} entries, got ${actual && actual.length}`);
    expected.forEach((e, i) => compare(e, actual[i], `${path}[${i}]`));
  } else if (expected && typeof expected === "object") {
    for (const k of Object.keys(expected)) compare(expected[k], actual ? actual[k] : undefined, `${path}.${k}`);
  } else if (expected !== actual) {
    throw new Error(`${path}: expected ${JSON.stringify(expected)}, got ${JSON.stringify(actual)}`);
  }
}

// Quaternions as [x, y, z, w]: Hamilton product and rotation of a vector.
function qmul(a, b) {
  const [ax, ay, az, aw] = a, [bx, by, bz, bw] = b;
  return [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
          aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz];
}
function qrot(q, v) {
  const p = qmul(qmul(q, [v[0], v[1], v[2], 0]), [-q[0], -q[1], -q[2], q[3]]);
  return [p[0], p[1], p[2]];
}

function tfCompose(fixed, child, files) {
  const reader = new MessageReader(definitions("tf2_msgs/TFMessage"));
  const parent = new Map();
  for (const file of files) {
    const bytes = new Uint8Array(fs.readFileSync(file));
    for (const t of reader.readMessage(bytes).transforms) {
      const tr = t.transform.translation, r = t.transform.rotation;
      parent.set(t.child_frame_id, { frame: t.header.frame_id, p: [tr.x, tr.y, tr.z], q: [r.x, r.y, r.z, r.w] });
    }
  }
  // T_fixed_child = T_fixed_a * T_a_b * ... * T_z_child, built from the child up.
  let p = [0, 0, 0], q = [0, 0, 0, 1], frame = child, hops = 0;
  while (frame !== fixed) {
    const link = parent.get(frame);
    if (!link) throw new Error(`no transform to ${frame} (the tree from ${child} does not reach ${fixed})`);
    if (++hops > 1000) throw new Error(`a cycle above ${child}`);
    const moved = qrot(link.q, p);
    p = [moved[0] + link.p[0], moved[1] + link.p[1], moved[2] + link.p[2]];
    q = qmul(link.q, q);
    frame = link.frame;
  }
  process.stdout.write(JSON.stringify({ translation: p, rotation_xyzw: q, hops }) + "\n");
}

function main() {
  const [mode, type, input, other] = process.argv.slice(2);
  if (mode === "tf-compose") return tfCompose(type, input, process.argv.slice(5));
  const defs = definitions(type);
  if (mode === "encode") {
    const message = JSON.parse(fs.readFileSync(input, "utf8"));
    fs.writeFileSync(other, new MessageWriter(defs).writeMessage(message));
    return;
  }
  if (mode !== "check") throw new Error("usage: ros2_wire.js encode|check TYPE ...");
  const bytes = new Uint8Array(fs.readFileSync(input));
  // XCDR1 little-endian plain CDR: encapsulation kind 0x0001.
  if (bytes[0] !== 0 || bytes[1] !== 1) throw new Error(`encapsulation ${bytes[0]},${bytes[1]} is not CDR_LE`);
  const decoded = plain(new MessageReader(defs).readMessage(bytes));
  compare(JSON.parse(fs.readFileSync(other, "utf8")), decoded, type);
  const again = new MessageWriter(defs).writeMessage(decoded);
  const end = again.length;
  if (bytes.length < end || bytes.length > end + 3) throw new Error(`${bytes.length} bytes, the encoder makes ${end}`);
  for (let i = 4; i < end; ++i)
    if (bytes[i] !== again[i]) throw new Error(`byte ${i} is ${bytes[i]}, the encoder makes ${again[i]}`);
  for (let i = end; i < bytes.length; ++i) if (bytes[i] !== 0) throw new Error(`padding byte ${i} is not 0`);
  process.stdout.write(JSON.stringify({ ok: true, bytes: bytes.length, poses: decoded.poses ? decoded.poses.length : undefined }) + "\n");
}

try {
  main();
} catch (e) {
  process.stderr.write(`ros2_wire: ${e.message}\n`);
  process.exit(1);
}
