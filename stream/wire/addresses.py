"""Where streams go by default and how an address is read: the default host, every transport's default port,
the environment variable that holds the WebSocket token, and HOST:PORT parsing. Light enough for the CLI's help."""

from __future__ import annotations

from gesturecast.model.core.errors import GesturecastError

#: Host every publisher and listener uses when an address names none: loopback, nothing leaves the machine.
DEFAULT_HOST = "127.0.0.1"
#: Raw OSC (/gesturecast/...) destination port.
OSC_PORT = 9000
#: VMC protocol port (the Marionette's usual listening port).
VMC_PORT = 39539
#: WebSocket server (and browser viewer) port.
WS_PORT = 8765
#: UDP port the OSC control input (`--control-osc`) listens on.
CONTROL_OSC_PORT = 9001
#: Default port of each transport, by its flag name.
DEFAULT_PORTS: dict[str, int] = {"osc": OSC_PORT, "vmc": VMC_PORT, "ws": WS_PORT}
#: Environment variable read for the WebSocket token when --token is not given (keeps it out of the process list).
TOKEN_VARIABLE = "GESTURECAST_TOKEN"


def parse_hostport(text: str, default_host: str, default_port: int) -> tuple[str, int]:
    """Parse "HOST:PORT", "HOST", ":PORT", "PORT" or "[IPv6]:PORT" into (host, port), filling in the defaults."""
    value = text.strip()
    host, port_text = default_host, ""
    if value.startswith("["):
        end = value.find("]")
        rest = value[end + 1 :] if end > 0 else "?"
        if rest and not rest.startswith(":"):
            raise GesturecastError(f"{text!r}: expected [IPv6-ADDRESS]:PORT")
        host, port_text = value[1:end], rest[1:]
    elif value.isdigit():
        port_text = value
    elif value.count(":") == 1:
        host_part, port_text = value.split(":")
        host = host_part or default_host
    elif ":" in value:
        host = value  # a bare IPv6 address
    elif value:
        host = value
    if not host:
        raise GesturecastError(f"{text!r}: empty host name")
    if not port_text:
        return host, default_port
    return host, _parse_port(text, port_text)


def _parse_port(text: str, port_text: str) -> int:
    """Return the port number in `port_text`, or raise a GesturecastError naming the whole `text`."""
    if not port_text.isdigit():
        raise GesturecastError(f"{text!r}: port {port_text!r} is not a number")
    port = int(port_text)
    if not 0 < port < 65536:
        raise GesturecastError(f"{text!r}: port {port} is outside 1..65535")
    return port
