// The page's one WebSocket: binary frames (header + JPEG) against a credit, JSON events, and
// commands; STOP also goes by POST /api/stop, which works without the socket.

export const FRAME_KIND = 0x46; // 'F'
export const LABELS_KIND = 0x4c; // 'L'
export const FRAME_HEADER_LEN = 36;
const HEARTBEAT_MS = 250;
const RECONNECT_MS = 1000;

// The token from the page's address, for the socket and the POSTs (a cookie keeps it too).
export function tokenQuery() {
  const token = new URLSearchParams(location.search).get('token');
  return token ? `?token=${encodeURIComponent(token)}` : '';
}

export function decodeFrameHeader(buffer) {
  const v = new DataView(buffer);
  return {
    frameId: Number(v.getBigUint64(4, true)),
    captureNs: Number(v.getBigUint64(12, true)),
    wallUs: Number(v.getBigUint64(20, true)),
    width: v.getUint32(28, true),
    height: v.getUint32(32, true),
  };
}

export function decodeLabels(buffer) {
  const v = new DataView(buffer);
  const width = v.getUint32(4, true);
  const height = v.getUint32(8, true);
  const runs = v.getUint32(12, true);
  const labels = new Uint16Array(width * height);
  let at = 0;
  for (let k = 0; k < runs; k++) {
    const off = 16 + 6 * k;
    const label = v.getUint16(off, true);
    const n = v.getUint32(off + 2, true);
    labels.fill(label, at, at + n);
    at += n;
  }
  return { width, height, labels };
}

export class Connection {
  constructor(handlers) {
    this.handlers = handlers; // onFrame(header, bitmap), onLabels(l), onMessage(m), onOpen(), onClose()
    this.socket = null;
    this.open = false;
    this.heartbeat = null;
  }

  connect() {
    const scheme = location.protocol === 'https:' ? 'wss' : 'ws';
    const socket = new WebSocket(`${scheme}://${location.host}/ws${tokenQuery()}`);
    socket.binaryType = 'arraybuffer';
    this.socket = socket;
    socket.onopen = () => {
      this.open = true;
      this.heartbeat = setInterval(() => this.send({ cmd: 'ping' }), HEARTBEAT_MS);
      this.handlers.onOpen();
    };
    socket.onclose = () => {
      this.open = false;
      clearInterval(this.heartbeat);
      this.handlers.onClose();
      setTimeout(() => this.connect(), RECONNECT_MS);
    };
    socket.onmessage = (e) => this.receive(e.data);
  }

  receive(data) {
    if (typeof data === 'string') {
      let message;
      try {
        message = JSON.parse(data);
      } catch (err) {
        console.warn('not JSON from the server', err);
        return;
      }
      this.handlers.onMessage(message);
      return;
    }
    const kind = new Uint8Array(data, 0, 1)[0];
    if (kind === FRAME_KIND && data.byteLength > FRAME_HEADER_LEN) {
      const header = decodeFrameHeader(data);
      const jpeg = new Blob([new Uint8Array(data, FRAME_HEADER_LEN)], { type: 'image/jpeg' });
      createImageBitmap(jpeg)
        .then((bitmap) => this.handlers.onFrame(header, bitmap))
        .catch((err) => {
          console.warn('a frame did not decode', err);
          this.ready();
        });
    } else if (kind === LABELS_KIND) {
      this.handlers.onLabels(decodeLabels(data));
    }
  }

  send(command) {
    if (this.open) this.socket.send(JSON.stringify(command));
    return this.open;
  }

  // The frame is drawn: one credit for the next.
  ready() {
    this.send({ cmd: 'ready' });
  }

  // STOP on both paths: the socket (fastest) and POST /api/stop (works without the socket).
  stop(source) {
    this.send({ cmd: 'stop', source });
    return fetch(`/api/stop${tokenQuery()}`, { method: 'POST' }).catch(() => {});
  }
}
