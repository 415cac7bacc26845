"""`gesturecast monitor`: pure per-transport assemblers (bytes in, frames out), the UDP/WebSocket receivers, the
rate/delay/gap statistics, the PNG plot, and the Monitor (runner.py) that wires them to the command line."""

from gesturecast.stream.tools.monitor.frames import FrameArrival, JointSelection
from gesturecast.stream.tools.monitor.osc_assembler import OscAssembler, tags_match
from gesturecast.stream.tools.monitor.plot import plot_height, plot_image
from gesturecast.stream.tools.monitor.receivers import UdpReceiver, WsReceiver, websocket_url
from gesturecast.stream.tools.monitor.runner import Monitor, MonitorOptions
from gesturecast.stream.tools.monitor.stats import MonitorStats, MonitorSummary
from gesturecast.stream.tools.monitor.vmc_assembler import VmcAssembler, fk_plan, vmc_world_positions
from gesturecast.stream.tools.monitor.ws_assembler import WsAssembler

__all__ = [
    "FrameArrival",
    "JointSelection",
    "Monitor",
    "MonitorOptions",
    "MonitorStats",
    "MonitorSummary",
    "OscAssembler",
    "UdpReceiver",
    "VmcAssembler",
    "WsAssembler",
    "WsReceiver",
    "fk_plan",
    "plot_height",
    "plot_image",
    "tags_match",
    "vmc_world_positions",
    "websocket_url",
]
