"""Fuzzing the WebSocket server's control input: the parser only ever raises ProtocolError, and 10,000 hostile
messages plus raw malformed frames from another process leave the stream and a watching client untouched."""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import multiprocessing
import random
import socket
import struct
import threading
import time

import pytest
from websockets.asyncio.client import connect

from gesturecast.stream.wire.frame import StreamInfo
from gesturecast.stream.wire.ws_protocol import MAX_CONTROL_BYTES, Control, ProtocolError, decode_frame, parse_control
from gesturecast.stream.wire.ws_server import WebSocketServer
from helpers.osc import synthetic_frames, synthetic_info
from helpers.ws import publish_paced

FPS = 30.0


@pytest.fixture
def info() -> StreamInfo:
    return synthetic_info(30, 24)


VALID = [
    '{"type": "style", "name": "lively"}',
    '{"type": "blend", "name": "calm", "weight": 0.5}',
    '{"type": "variation", "seed": 3, "temperature": 0.5}',
    '{"type": "pause", "paused": true}',
]
VALUES = [
    None,
    True,
    False,
    0,
    -1,
    1.5,
    2**70,
    -(2**70),
    1e308,
    "",
    "x" * 300,
    "lively",
    "\u0000",
    "\ud800",
    [],
    {},
    [[[]]],
    {"a": {"b": 1}},
    "NaN",
    "\u202e",
    0.5,
    10.0,
    10.0001,
]


def fuzz_message(rng: random.Random) -> str | bytes:
    """One random, usually malformed control message (JSON mutations, random text and bytes, oversize)."""
    kind = rng.randrange(8)
    if kind == 0:
        return rng.randbytes(rng.randrange(0, 300))
    if kind == 1:
        return "".join(chr(rng.randrange(32, 0x2FF)) for _ in range(rng.randrange(0, 200)))
    if kind == 2:
        text = rng.choice(VALID)
        return text[: rng.randrange(len(text))]
    if kind == 3:
        depth = rng.randrange(1, 5000)
        return "[" * depth + "]" * rng.randrange(depth + 1)
    if kind == 4:
        return '{"type": "style", "name": "' + "n" * rng.randrange(MAX_CONTROL_BYTES - 40, 3 * MAX_CONTROL_BYTES) + '"}'
    if kind == 5:
        text = list(rng.choice(VALID))
        for _ in range(rng.randrange(1, 4)):
            text[rng.randrange(len(text))] = chr(rng.randrange(0, 128))
        return "".join(text)
    message = json.loads(rng.choice(VALID))
    for _ in range(rng.randrange(1, 3)):
        key = rng.choice([*message, "type", "name", "weight", "seed", "temperature", "paused", "extra"])
        if rng.random() < 0.3:
            message.pop(key, None)
        else:
            message[key] = rng.choice(VALUES + ["style", "blend", "variation", "pause"])
    return json.dumps(message, allow_nan=True)


def test_parse_control_fuzz_only_ever_raises_protocol_error() -> None:
    rng = random.Random(8)
    outcomes = {"ok": 0, "refused": 0}
    for _ in range(10_000):
        message = fuzz_message(rng)
        try:
            control = parse_control(message)
        except ProtocolError:
            outcomes["refused"] += 1
            continue
        outcomes["ok"] += 1
        assert control is None or type(control).__name__.endswith("Control")
    assert outcomes["refused"] > 8000 and outcomes["ok"] > 0


def malformed_frames(rng: random.Random) -> list[bytes]:
    """Raw WebSocket frames that break the protocol in different ways (each sent after a valid handshake)."""
    mask = b"\x01\x02\x03\x04"

    def masked(payload: bytes) -> bytes:
        return bytes(b ^ mask[i % 4] for i, b in enumerate(payload))

    return [
        b"\x81\x05hello",  # unmasked client frame
        b"\x83\x80" + mask,  # reserved opcode 3
        b"\xc1\x85" + mask + masked(b"hello"),  # RSV1 set without an extension
        b"\x81\x82" + mask + masked(b"\xff\xfe"),  # text frame that is not UTF-8
        b"\x89\xfe" + struct.pack(">H", 200) + mask + masked(b"p" * 200),  # control frame over 125 bytes
        b"\x09\x80" + mask,  # fragmented ping
        b"\x81\xff" + struct.pack(">Q", 2**63 - 1) + mask,  # absurd length
        b"\x01\x83" + mask + masked(b"abc") + b"\x82\x80" + mask,  # new data frame inside a fragmented one
        b"\x88\x81" + mask + masked(b"\x03"),  # close frame with a 1-byte payload
        rng.randbytes(64),
    ]


def raw_attack(port: int, payload: bytes) -> None:
    """Complete a handshake on a raw socket, send `payload`, read until the server hangs up."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(
            f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        sock.sendall(payload)
        deadline = time.monotonic() + 5
        try:
            while time.monotonic() < deadline and sock.recv(65536):
                pass
        except (ConnectionResetError, TimeoutError):
            pass


FUZZ_SEED, FUZZ_MESSAGES, FUZZ_CONNECTIONS = 1, 10_000, 5
FUZZ_RATE = 400.0  # messages per second on each connection: 20 times the rate limit


def attacker_process(port: int, queue: multiprocessing.Queue) -> None:
    """In its own process, as an attacker would be: FUZZ_MESSAGES hostile messages over FUZZ_CONNECTIONS
    connections, and raw malformed frames on fresh connections alongside."""
    rng = random.Random(FUZZ_SEED)
    messages = [fuzz_message(rng) for _ in range(FUZZ_MESSAGES)]
    url = f"ws://127.0.0.1:{port}/"

    async def fuzzer(batch: list[str | bytes]) -> None:
        async with connect(url, compression=None, proxy=None, max_size=None) as client:
            await client.recv()
            started = time.monotonic()
            for index, message in enumerate(batch):
                await client.send(message)
                await asyncio.sleep(max(0.0, started + index / FUZZ_RATE - time.monotonic()))

    def raw_attacks() -> None:
        for payload in malformed_frames(random.Random(FUZZ_SEED)) * 3:
            raw_attack(port, payload)

    async def attack() -> None:
        await asyncio.gather(
            *(fuzzer(messages[k::FUZZ_CONNECTIONS]) for k in range(FUZZ_CONNECTIONS)), asyncio.to_thread(raw_attacks)
        )

    asyncio.run(attack())
    queue.put("done")


class LoopStalls:
    """Watches a server's event loop from inside it: every tick of TICK s records the wall time it took and the
    CPU time the server thread used meanwhile, telling a loop busy with input from one the OS descheduled."""

    TICK = 0.005

    def __init__(self, server: WebSocketServer) -> None:
        self.ticks: list[tuple[float, float]] = []
        self._running = True
        self._future = asyncio.run_coroutine_threadsafe(self._watch(), server._loop)  # test-only peek

    async def _watch(self) -> None:
        while self._running:
            wall, cpu = time.perf_counter(), time.thread_time()
            await asyncio.sleep(self.TICK)
            self.ticks.append((time.perf_counter() - wall, time.thread_time() - cpu))

    def stop(self) -> None:
        self._running = False
        self._future.result(timeout=5)

    @property
    def cpu_seconds(self) -> float:
        """CPU time the server thread used while watched."""
        return sum(cpu for _, cpu in self.ticks)

    def descheduled_frames(self, fps: float) -> int:
        """Frame periods lost in ticks longer than a frame during which the thread mostly did not run."""
        return sum(math.ceil(wall * fps) for wall, cpu in self.ticks if wall > 1 / fps and cpu < 0.5 * wall)


def test_fuzzing_leaves_the_stream_and_other_clients_untouched(info: StreamInfo) -> None:
    """10,000 hostile messages plus raw malformed frames from another process, while a watching client must
    see every frame in order. The rate limit is lifted so every message reaches the parser (the worst case).
    A frame can only go missing when the server loop falls a whole frame period behind: the loop must never
    be busy that long. Two causes outside the server are excused and reported: the OS descheduling the server
    (a shared, overloaded machine), and the publisher itself falling behind and catching up with frames less
    than half a period apart, which the server rightly coalesces into the newest."""
    controls: list[Control] = []
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    attack_over = threading.Event()
    published_at: list[float] = []
    with WebSocketServer("127.0.0.1", 0, info=info, on_control=controls.append, control_rate=1e9) as server:
        url = f"ws://127.0.0.1:{server.port}/"
        stalls = LoopStalls(server)

        def publish_during_attack() -> int:
            frames = synthetic_frames(info, 10**6)
            until_over = itertools.takewhile(lambda _: not attack_over.is_set(), frames)
            return publish_paced(server, until_over, FPS, published_at)

        async def scenario() -> tuple[list[int], int, int]:
            watcher = await connect(url, compression=None, proxy=None)
            await watcher.recv()
            publishing = asyncio.create_task(asyncio.to_thread(publish_during_attack))
            attacker = context.Process(target=attacker_process, args=(server.port, queue), daemon=True)
            attacker.start()
            received: list[int] = []
            while not publishing.done() or len(received) < publishing.result():
                try:
                    message = await asyncio.wait_for(watcher.recv(), 0.5)
                except TimeoutError:
                    if publishing.done():
                        break
                    continue
                if isinstance(message, bytes):
                    received.append(decode_frame(message).index)
                if not attack_over.is_set() and not queue.empty():
                    attack_over.set()
            await asyncio.to_thread(attacker.join, 10)
            late = await connect(url, compression=None, proxy=None)  # the server still accepts newcomers
            hello = json.loads(await late.recv())
            await late.close()
            await watcher.close()
            return received, await publishing, len(hello["joint_names"])

        received, published, joints = asyncio.run(scenario())
        stalls.stop()
        stats = server.stats
    missing = sorted(set(range(published)) - set(received))
    descheduled = stalls.descheduled_frames(FPS)
    caught_up = [i for i in missing if i + 1 < len(published_at) and published_at[i + 1] - published_at[i] < 0.5 / FPS]
    cpu_per_message = stalls.cpu_seconds / FUZZ_MESSAGES
    print(
        f"fuzz: {published} frames published during the attack, the watcher missed {len(missing)} "
        f"(frame periods the OS descheduled the server: {descheduled}; frames the late publisher followed within "
        f"half a period: {len(caught_up)}); server CPU {cpu_per_message * 1e6:.0f} us per hostile message"
    )
    assert received == sorted(received) and received[-1] == published - 1 and published >= 30
    unexplained = len(missing) - len(caught_up)
    assert unexplained <= descheduled, f"the watching client saw a gap the machine's load does not explain: {missing}"
    assert len(missing) == stats.frames_coalesced
    assert cpu_per_message < 300e-6, "hostile messages cost the server too much CPU"
    assert joints == info.joint_count
    rng = random.Random(FUZZ_SEED)
    valid = [m for m in (fuzz_message(rng) for _ in range(FUZZ_MESSAGES)) if _parses(m)]
    assert len(controls) == len(valid) > 0
    assert all(isinstance(c, Control) for c in controls)


def _parses(message: str | bytes) -> bool:
    """Whether the server passes `message` on: a valid control whose style or blend names a style of the stream."""
    try:
        control = parse_control(message)
    except ProtocolError:
        return False
    return control is not None and getattr(control, "name", "calm") in synthetic_info(30, 24).styles
