// The gesturecast WebSocket protocol, read side: the JSON hello and the little-endian binary frames
// (layout in stream/wire/ws_protocol.py: 24-byte header, then float32 root, joint rotations and positions,
// humanoid rotations). Pure functions, no DOM, so they can be reasoned about (and tested) alone.

export const MAGIC = "GCF1";
export const HEADER_BYTES = 24;
export const PROTOCOL_VERSION = 1;

const LITTLE_ENDIAN_HOST = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

/** Parse and check the hello text; throws an Error saying what is wrong. */
export function parseHello(text) {
  const hello = JSON.parse(text);
  if (hello.type !== "hello") throw new Error(`expected a hello, got type ${JSON.stringify(hello.type)}`);
  if (hello.version !== PROTOCOL_VERSION) throw new Error(`protocol version ${hello.version}, this viewer reads ${PROTOCOL_VERSION}`);
  const count = hello.joint_names.length;
  if (hello.parents.length !== count) throw new Error("hello: joint_names and parents differ in length");
  hello.parents.forEach((parent, index) => {
    if (!(parent >= -1 && parent < index)) throw new Error(`hello: joint ${index} has parent ${parent}`);
  });
  if (hello.binary.magic !== MAGIC || hello.binary.endianness !== "little") throw new Error("hello: unknown binary layout");
  return {
    jointNames: hello.joint_names,
    parents: Int32Array.from(hello.parents),
    restOffsets: hello.rest_offsets,
    fps: hello.fps,
    units: hello.units,
    coordinates: hello.coordinates,
    styles: hello.styles ?? [],
    humanoidBones: hello.humanoid_bones ?? [],
    controls: hello.controls ?? [],
    frameBytes: hello.binary.frame_bytes,
  };
}

/** Bytes of one frame for J joints and H humanoid bones (as ws_protocol.frame_size). */
export function frameSize(joints, humanoid) {
  return HEADER_BYTES + 4 * (7 + 7 * joints + 4 * humanoid);
}

/** Float32 values of the frame body, as a view when the host is little-endian, else a copy. */
function bodyFloats(buffer, count) {
  if (LITTLE_ENDIAN_HOST) return new Float32Array(buffer, HEADER_BYTES, count);
  const view = new DataView(buffer, HEADER_BYTES, count * 4);
  return Float32Array.from({ length: count }, (_, i) => view.getFloat32(i * 4, true));
}

/** Decode one binary frame (an ArrayBuffer); throws on a wrong magic or length. Quaternions stay w,x,y,z. */
export function decodeFrame(buffer) {
  if (buffer.byteLength < HEADER_BYTES) throw new Error(`frame of ${buffer.byteLength} bytes is shorter than its header`);
  const view = new DataView(buffer);
  const magic = String.fromCharCode(...new Uint8Array(buffer, 0, 4));
  if (magic !== MAGIC) throw new Error(`bad frame magic ${JSON.stringify(magic)}`);
  const joints = view.getUint16(16, true);
  const humanoid = view.getUint16(18, true);
  if (buffer.byteLength !== frameSize(joints, humanoid)) {
    throw new Error(`frame of ${buffer.byteLength} bytes, expected ${frameSize(joints, humanoid)}`);
  }
  const values = bodyFloats(buffer, 7 + 7 * joints + 4 * humanoid);
  const ends = [3, 7, 7 + 4 * joints, 7 + 7 * joints, 7 + 7 * joints + 4 * humanoid];
  return {
    index: view.getUint32(4, true),
    time: view.getFloat64(8, true),
    audioLevel: view.getFloat32(20, true),
    jointCount: joints,
    humanoidCount: humanoid,
    rootPosition: values.subarray(0, ends[0]),
    rootRotation: values.subarray(ends[0], ends[1]),
    localRotations: values.subarray(ends[1], ends[2]),
    worldPositions: values.subarray(ends[2], ends[3]),
    humanoidRotations: values.subarray(ends[3], ends[4]),
  };
}

/** The JSON control messages the server accepts (stream/wire/ws_protocol.py parse_control). */
export const controlMessages = {
  style: (name) => ({ type: "style", name }),
  blend: (name, weight) => ({ type: "blend", name, weight: Math.min(1, Math.max(0, weight)) }),
  variation: (seed, temperature) => ({ type: "variation", seed, temperature }),
  pause: (paused) => ({ type: "pause", paused }),
};
