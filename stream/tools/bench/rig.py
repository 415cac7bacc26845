"""What one frame passes through after the model in the bench: the engine's frame filling (retargeting) and the
OSC and VMC publishers, sending to a local UDP socket that is drained outside the timings."""

from __future__ import annotations

import socket
from typing import Any

from gesturecast.model.geometry.retarget import Retargeter
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.stream.live.engine import Engine
from gesturecast.stream.live.session import pick_skeleton_map, stream_info
from gesturecast.stream.live.sources import NoAudio
from gesturecast.stream.live.streaming_generator import Pose, StreamingGenerator
from gesturecast.stream.wire.frame import Frame
from gesturecast.stream.wire.osc_publisher import OscPublisher
from gesturecast.stream.wire.vmc_publisher import VmcPublisher


class UdpSink:
    """A local UDP socket the publishers send to; drained between frames, outside the timings."""

    def __init__(self) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.setblocking(False)
        self.port = int(self.socket.getsockname()[1])

    def drain(self) -> int:
        """Read and drop every datagram waiting; returns how many there were."""
        count = 0
        while True:
            try:
                self.socket.recv(65536)
            except BlockingIOError:
                return count
            count += 1

    def close(self) -> None:
        """Close the socket."""
        self.socket.close()


class FrameRig:
    """What one frame passes through after the model: the engine's frame filling (retargeting) and
    the OSC and VMC publishers sending to a local UDP sink."""

    def __init__(
        self,
        model: PretrainedModel,
        generator: StreamingGenerator,
        sink: UdpSink | None = None,
        retargeter: Retargeter | None = None,
    ) -> None:
        """`sink`: where to send (shared by many rigs; closed by its owner), or a new one owned by this rig;
        `retargeter`: one shared by many rigs (as `stream --avatars` shares one per model), else the model's own."""
        retargeter = pick_skeleton_map(model, None) if retargeter is None else retargeter
        info = stream_info(model, retargeter)
        self._owns_sink = sink is None
        self.sink = UdpSink() if sink is None else sink
        self.publishers: list[Any] = [OscPublisher("127.0.0.1", self.sink.port, info=info)]
        if retargeter is not None:
            self.publishers.append(VmcPublisher("127.0.0.1", self.sink.port, info=info))
        self.engine = Engine(NoAudio(), generator, info, [], retargeter, status=None)
        self.retargets = retargeter is not None

    def publish(self, pose: Pose) -> None:
        """Fill the frame and send it."""
        self.send(self.engine.fill(pose))

    def send(self, frame: Frame) -> None:
        """Send an already filled frame to every publisher."""
        for publisher in self.publishers:
            publisher.publish(frame)

    def close(self) -> None:
        """Close the publishers and the sink."""
        for publisher in self.publishers:
            publisher.close()
        if self._owns_sink:
            self.sink.close()
