// One WebSocket to the gesturecast server that keeps itself open: the first text message is the hello,
// later text messages are server notices (style changes), binary messages are frames. When the socket
// closes it reconnects after an exponential backoff (0.5 s doubling to 4 s, with jitter), reset by
// every successful hello, so a restarted server is picked up within a few seconds.

import { decodeFrame, parseHello } from "./protocol.js";

export const BACKOFF_FIRST_MS = 500;
export const BACKOFF_MAX_MS = 4000;

/** The delay before reconnect attempt number `attempt` (0-based), in ms, with up to 20 % jitter. */
export function backoffDelay(attempt, random = Math.random) {
  const base = Math.min(BACKOFF_MAX_MS, BACKOFF_FIRST_MS * 2 ** attempt);
  return base * (1 + 0.2 * random());
}

export class StreamConnection {
  /** `handlers`: onHello(hello), onFrame(frame, arrivalMs), onNotice(message), onState(state, detail). */
  constructor(url, handlers) {
    this.url = url;
    this.label = new URL(url).host; // shown to the user: no path, no token
    this.handlers = handlers;
    this.socket = null;
    this.hello = null;
    this.attempt = 0;
    this.connections = 0;
    this.badMessages = 0;
    this.retryTimer = null;
  }

  /** Open the socket (and keep reopening it until close() is called). */
  open() {
    this.closed = false;
    this.handlers.onState("connecting", this.label);
    const socket = new WebSocket(this.url);
    socket.binaryType = "arraybuffer";
    socket.onmessage = (event) => this.receive(event.data);
    socket.onclose = () => this.scheduleRetry();
    this.socket = socket;
  }

  /** Handle one message: hello first, then frames and notices; a bad message is counted, never fatal. */
  receive(data) {
    const arrival = performance.now();
    try {
      if (typeof data !== "string") {
        if (this.hello) this.handlers.onFrame(decodeFrame(data, this.hello.face.length, this.hello.fingers.length), arrival);
      } else if (this.hello === null) {
        this.hello = parseHello(data);
        this.attempt = 0;
        this.connections += 1;
        this.handlers.onHello(this.hello);
        this.handlers.onState("connected", this.label);
      } else {
        this.handlers.onNotice(JSON.parse(data));
      }
    } catch (error) {
      this.badMessages += 1;
      console.warn("gesturecast: ignored a message:", error.message);
    }
  }

  /** After a close: wait the backoff delay, then open again. */
  scheduleRetry() {
    this.socket = null;
    this.hello = null;
    if (this.closed) return;
    const delay = backoffDelay(this.attempt);
    this.attempt += 1;
    this.handlers.onState("reconnecting", `retry in ${(delay / 1000).toFixed(1)} s`);
    this.retryTimer = setTimeout(() => this.open(), delay);
  }

  /** Send a control message (an object, sent as JSON); false when not connected. */
  send(message) {
    if (!this.socket || this.socket.readyState !== WebSocket.OPEN || !this.hello) return false;
    this.socket.send(JSON.stringify(message));
    return true;
  }

  /** Stop for good (no reconnect). */
  close() {
    this.closed = true;
    clearTimeout(this.retryTimer);
    if (this.socket) this.socket.close();
  }
}
