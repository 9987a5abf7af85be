/**
 * Cuts a Rerun recording's byte stream (an .rrd file read as it grows) into pieces the viewer can
 * decode one by one: each piece is the stream's 12-byte header followed by whole messages.
 *
 * The viewer's channel decodes every piece it is given as a stream of its own, so a piece cut in
 * the middle of a message, or without the header, is refused ("Not an RRD file"). The .rrd layout
 * (rerun 0.41): "RRF2", 4 bytes of version, 4 of options; then messages, each a 16-byte header
 * (kind and length, little-endian u64) and its payload; kind 0 ends the stream (a footer follows).
 */
export const HEADER_BYTES = 12;
const MESSAGE_HEADER_BYTES = 16;
/** no message of a session's recording comes near this; beyond it the stream is not understood */
const MAX_MESSAGE_BYTES = 256 * 1024 * 1024;

export class RrdFramer {
  private header: Uint8Array | null = null;
  private pending = new Uint8Array(0);
  private ended = false;

  /** The bytes that arrived; returns a piece to give the viewer, or null if none is whole yet. */
  push(bytes: Uint8Array): Uint8Array | null {
    if (this.ended || bytes.length === 0) return null;
    const all = new Uint8Array(this.pending.length + bytes.length);
    all.set(this.pending);
    all.set(bytes, this.pending.length);
    let at = 0;
    if (this.header === null) {
      if (all.length < HEADER_BYTES) {
        this.pending = all;
        return null;
      }
      const fourcc = String.fromCharCode(...all.subarray(0, 4));
      if (fourcc !== "RRF2") throw new Error(`not a Rerun recording (it starts with ${JSON.stringify(fourcc)})`);
      this.header = all.slice(0, HEADER_BYTES);
      at = HEADER_BYTES;
    }
    const view = new DataView(all.buffer, all.byteOffset, all.byteLength);
    const start = at;
    while (all.length - at >= MESSAGE_HEADER_BYTES) {
      const kind = view.getBigUint64(at, true);
      const len = view.getBigUint64(at + 8, true);
      if (kind === 0n) {
        this.ended = true;
        break;
      } // the end marker: what follows is a footer
      if (len > BigInt(MAX_MESSAGE_BYTES))
        throw new Error(`a message of ${len} bytes: the recording is not understood`);
      const next = at + MESSAGE_HEADER_BYTES + Number(len);
      if (next > all.length) break; // this message is not whole yet
      at = next;
    }
    this.pending = this.ended ? new Uint8Array(0) : all.slice(at);
    if (at === start) return null;
    const piece = new Uint8Array(HEADER_BYTES + (at - start));
    piece.set(this.header);
    piece.set(all.subarray(start, at), HEADER_BYTES);
    return piece;
  }
}
