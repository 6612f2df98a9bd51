"""Where a device link goes: Modbus RTU framing over a TCP socket or over a serial port.

=============================================  ==============================================
``tcp://HOST:PORT``                            Modbus TCP (MBAP framing): an Ethernet device
``socket://HOST:PORT``                         RTU frames over TCP (a serial device server, or
                                               the simulated drive on loopback)
``serial:/dev/ttyUSB0``                        RTU on a serial port (a USB-RS485 adapter),
                                               19200 baud, 8 data bits, even parity, 1 stop bit
``serial:/dev/ttyUSB0?baud=9600&parity=N``     the same with other line settings: ``baud``
                                               (1200 ... 115200), ``parity`` (N, E, O),
                                               ``stopbits`` (1, 2), ``bytesize`` (7, 8)
=============================================  ==============================================

``serial:///dev/ttyUSB0`` is read as ``serial:/dev/ttyUSB0``. The defaults are the S7-200 SMART's
and most servo drives' Modbus RTU defaults (19200 8E1). Anything else is refused with what is
wrong, before a link is opened.
"""

from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import parse_qsl

__all__ = ["LinkUrl", "parse_link_url", "modbus_client", "cannot_open", "BAUD_RATES", "FORMS"]

BAUD_RATES = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)
FORMS = ("socket://HOST:PORT, tcp://HOST:PORT or "
         "serial:DEVICE[?baud=19200&parity=E&stopbits=1&bytesize=8]")


@dataclass(frozen=True)
class LinkUrl:
    kind: str                  # "tcp" (RTU over TCP), "mbap" (Modbus TCP) or "serial"
    host: str = ""             # tcp
    port: int = 0
    device: str = ""           # serial
    baudrate: int = 19200
    parity: str = "E"
    stopbits: int = 1
    bytesize: int = 8

    def __str__(self) -> str:
        if self.kind == "tcp":
            return f"socket://{self.host}:{self.port}"
        if self.kind == "mbap":
            return f"tcp://{self.host}:{self.port}"
        return (f"serial:{self.device}?baud={self.baudrate}&parity={self.parity}"
                f"&stopbits={self.stopbits}&bytesize={self.bytesize}")

    @property
    def line(self) -> str:
        """The line settings as a drive's manual writes them: ``19200 8E1``."""
        return f"{self.baudrate} {self.bytesize}{self.parity}{self.stopbits}"


def _socket(url: str, rest: str, kind: str = "tcp") -> LinkUrl:
    host, sep, port = rest.rpartition(":")
    scheme = "socket" if kind == "tcp" else "tcp"
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"link {url!r}: expected {scheme}://HOST:PORT with a port 1..65535")
    return LinkUrl(kind, host=host, port=int(port))


def _choice(url: str, key: str, value: str, allowed: tuple, cast=int):
    try:
        v = cast(value)
    except ValueError:
        v = None
    if v not in allowed:
        raise ValueError(f"link {url!r}: {key}={value!r} is not one of "
                         f"{', '.join(str(a) for a in allowed)}")
    return v


def _serial(url: str, rest: str) -> LinkUrl:
    if rest.startswith("//"):
        rest = rest[2:]
    device, _, query = rest.partition("?")
    if not device:
        raise ValueError(f"link {url!r}: no serial device (expected serial:/dev/ttyUSB0)")
    settings = {"baudrate": 19200, "parity": "E", "stopbits": 1, "bytesize": 8}
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise ValueError(f"link {url!r}: the settings after '?' are not key=value pairs "
                         f"joined by '&'") from None
    for key, value in pairs:
        if key == "baud":
            settings["baudrate"] = _choice(url, key, value, BAUD_RATES)
        elif key == "parity":
            settings["parity"] = _choice(url, key, value.upper(), ("N", "E", "O"), str)
        elif key == "stopbits":
            settings["stopbits"] = _choice(url, key, value, (1, 2))
        elif key == "bytesize":
            settings["bytesize"] = _choice(url, key, value, (7, 8))
        else:
            raise ValueError(f"link {url!r}: unknown setting {key!r} (baud, parity, stopbits, "
                             f"bytesize)")
    return LinkUrl("serial", device=device, **settings)


def parse_link_url(url: str) -> LinkUrl:
    """A link URL (the forms in the module's table) as a :class:`LinkUrl`; a ValueError that
    names what is wrong otherwise."""
    if url.startswith("socket://"):
        return _socket(url, url[len("socket://"):])
    if url.startswith("tcp://"):
        return _socket(url, url[len("tcp://"):], "mbap")
    if url.startswith("serial:"):
        return _serial(url, url[len("serial:"):])
    raise ValueError(f"link {url!r}: expected {FORMS}")


def modbus_client(url: LinkUrl, timeout_s: float):
    """The pymodbus async client for a link: RTU on a serial port, RTU over TCP (socket://),
    Modbus TCP (tcp://); no retries (the caller counts a missed answer), quick reconnects."""
    from pymodbus import FramerType
    from pymodbus.client import AsyncModbusSerialClient, AsyncModbusTcpClient
    if url.kind == "serial":
        return AsyncModbusSerialClient(url.device, framer=FramerType.RTU, baudrate=url.baudrate,
                                       parity=url.parity, stopbits=url.stopbits,
                                       bytesize=url.bytesize, timeout=timeout_s, retries=0,
                                       reconnect_delay=0.1, reconnect_delay_max=1.0)
    framer = FramerType.SOCKET if url.kind == "mbap" else FramerType.RTU
    return AsyncModbusTcpClient(url.host, port=url.port, framer=framer, timeout=timeout_s,
                                retries=0, reconnect_delay=0.1, reconnect_delay_max=1.0)


def cannot_open(url: LinkUrl) -> str:
    """Why a link's client did not connect, as far as can be told from here."""
    if url.kind == "serial":
        import os
        if not os.path.exists(url.device):
            return f"cannot open serial port {url.device}: no such device"
        return f"cannot open serial port {url.device} ({url.line})"
    return f"cannot connect to {url}"
