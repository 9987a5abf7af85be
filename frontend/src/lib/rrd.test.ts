import { describe, expect, it } from "vitest";
import { HEADER_BYTES, RrdFramer } from "./rrd";

const header = new Uint8Array([0x52, 0x52, 0x46, 0x32, 0, 41, 0, 0, 1, 2, 0, 0]); // "RRF2" 0.41
function message(kind: number, payload: number[]): Uint8Array {
  const out = new Uint8Array(16 + payload.length);
  const v = new DataView(out.buffer);
  v.setBigUint64(0, BigInt(kind), true);
  v.setBigUint64(8, BigInt(payload.length), true);
  out.set(payload, 16);
  return out;
}
function concat(...parts: Uint8Array[]): Uint8Array {
  const out = new Uint8Array(parts.reduce((n, p) => n + p.length, 0));
  let at = 0;
  for (const p of parts) {
    out.set(p, at);
    at += p.length;
  }
  return out;
}

describe("RrdFramer", () => {
  const m1 = message(1, [1, 2, 3]);
  const m2 = message(2, [4, 5, 6, 7, 8]);
  const stream = concat(header, m1, m2, message(0, []), new Uint8Array([9, 9, 9])); // end + footer

  it("gives the header and whole messages, whatever the cuts", () => {
    for (let cut = 1; cut < stream.length; cut++) {
      const f = new RrdFramer();
      const pieces = [f.push(stream.subarray(0, cut)), f.push(stream.subarray(cut))].filter(
        (p): p is Uint8Array => p !== null,
      );
      // every piece starts with the header; their messages, put together, are m1 then m2
      for (const p of pieces) expect(Array.from(p.subarray(0, HEADER_BYTES))).toEqual(Array.from(header));
      const body = concat(...pieces.map((p) => p.subarray(HEADER_BYTES)));
      expect(Array.from(body)).toEqual(Array.from(concat(m1, m2)));
    }
  });

  it("byte by byte too, and nothing after the end marker", () => {
    const f = new RrdFramer();
    const pieces: Uint8Array[] = [];
    for (const b of stream) {
      const p = f.push(new Uint8Array([b]));
      if (p) pieces.push(p);
    }
    expect(pieces.length).toBe(2);
    expect(f.push(new Uint8Array([1, 2, 3]))).toBeNull();
  });

  it("refuses what is not a recording", () => {
    expect(() => new RrdFramer().push(new TextEncoder().encode("<html>not a recording"))).toThrow(
      /not a Rerun recording/,
    );
  });
});
