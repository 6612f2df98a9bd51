"""The CAN guidance link (Zheng et al. 2023, sec. 2.3.2): the vision computer sends the guidance
line, the boom ECU receives it. Message layouts live in ``host/can/fieldplc.dbc`` and are
encoded and decoded with cantools only; the bus is python-can, its interface and channel
configuration (``virtual`` by default and in tests; ``socketcan``, ``slcan``, ``pcan`` ... on
hardware).

:class:`GuidanceReceiver` is a runtime driver: before each scan it takes every frame waiting on
the bus without blocking, rejects (and counts) frames with an unknown ID, a wrong length or a
value outside its DBC range, and puts the newest valid guidance into V memory for the boom
program (block at ``GUIDANCE_BASE``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import can
import cantools

from plc.boom_program import GUIDANCE_BASE, put_guidance
from plc.image import ProcessImage

__all__ = ["DBC_PATH", "load_dbc", "open_bus", "Guidance", "encode_guidance", "decode_guidance",
           "GuidanceSender", "GuidanceReceiver", "FrameError", "GUIDANCE_BASE", "record",
           "replay_log"]

DBC_PATH = Path(__file__).resolve().parent / "can" / "fieldplc.dbc"
# The V-memory block the receiver fills (GUIDANCE_BASE, plc.boom_program.put_guidance):
# VW+0 heading (0.01 deg), VW+2 offset (0.01 cm), VW+4 aim distance (0.1 cm), VB+6 frame
# counter, VB+7 flags (bit0 valid, bit1 new frame), VW+8 quality (%), VW+10 bad frames (wraps)

_DB = None


def load_dbc() -> cantools.database.Database:
    global _DB
    if _DB is None:
        _DB = cantools.database.load_file(str(DBC_PATH))
    return _DB


def open_bus(interface: str = "virtual", channel: str = "fieldplc", **kwargs) -> can.BusABC:
    """A python-can bus from configuration. ``udp_multicast`` is refused: it sends through the
    default route, off this machine."""
    if interface == "udp_multicast":
        raise ValueError("interface udp_multicast is refused: it sends off the machine; use "
                         "virtual (tests, simulation) or a real interface such as socketcan")
    return can.Bus(interface=interface, channel=channel, **kwargs)


class FrameError(ValueError):
    """A CAN frame that is not a valid guidance message; the text says why."""


@dataclass(frozen=True)
class Guidance:
    heading_deg: float
    offset_cm: float
    aim_distance_cm: float
    frame_counter: int
    valid: bool = True
    quality_pct: int = 100


def encode_guidance(g: Guidance) -> can.Message:
    msg = load_dbc().get_message_by_name("GUIDANCE")
    try:
        data = msg.encode({"heading_deg": g.heading_deg, "offset_cm": g.offset_cm,
                           "aim_distance_cm": g.aim_distance_cm,
                           "frame_counter": g.frame_counter & 0xFF,
                           "valid": 1 if g.valid else 0, "quality_pct": g.quality_pct},
                          scaling=True, strict=True)
    except (cantools.database.EncodeError, KeyError) as exc:
        raise FrameError(f"guidance cannot be encoded: {exc}") from None
    return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False)


def decode_guidance(frame: can.Message) -> Guidance:
    """Decode a GUIDANCE frame; FrameError names what is wrong."""
    db = load_dbc()
    msg = db.get_message_by_name("GUIDANCE")
    if frame.arbitration_id != msg.frame_id or frame.is_extended_id:
        raise FrameError(f"unknown CAN ID 0x{frame.arbitration_id:X} (guidance is "
                         f"0x{msg.frame_id:X})")
    if len(frame.data) != msg.length:
        raise FrameError(f"guidance frame with DLC {len(frame.data)}, expected {msg.length}")
    values = msg.decode(bytes(frame.data), scaling=True, decode_choices=False)
    for sig in msg.signals:
        v = values[sig.name]
        if (sig.minimum is not None and v < sig.minimum - 1e-9) or \
                (sig.maximum is not None and v > sig.maximum + 1e-9):
            raise FrameError(f"guidance signal {sig.name} = {v:g} outside "
                             f"{sig.minimum:g}..{sig.maximum:g}")
    return Guidance(values["heading_deg"], values["offset_cm"], values["aim_distance_cm"],
                    int(values["frame_counter"]), bool(values["valid"]),
                    int(values["quality_pct"]))


class GuidanceSender:
    """The vision side: sends one guidance frame a camera frame."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.counter = 0

    def send(self, heading_deg: float, offset_cm: float, aim_distance_cm: float,
             valid: bool = True, quality_pct: int = 100) -> Guidance:
        g = Guidance(heading_deg, offset_cm, aim_distance_cm, self.counter, valid, quality_pct)
        self.bus.send(encode_guidance(g))
        self.counter = (self.counter + 1) & 0xFF
        return g


class GuidanceReceiver:
    """The ECU side as a runtime driver (see the module docstring)."""

    name = "can-guidance"

    def __init__(self, bus: can.BusABC, max_frames_per_scan: int = 64) -> None:
        self.bus = bus
        self.max_frames = max_frames_per_scan
        self.received = 0
        self.bad_frames = 0
        self.last_error = ""
        self.latest: Guidance | None = None

    def open(self, image: ProcessImage) -> None:
        pass

    def read_inputs(self, image: ProcessImage, now_ms: int) -> None:
        new = False
        for _ in range(self.max_frames):
            frame = self.bus.recv(timeout=0.0)
            if frame is None:
                break
            if frame.is_error_frame or frame.is_remote_frame:
                self.bad_frames += 1
                self.last_error = "error or remote frame"
                continue
            try:
                g = decode_guidance(frame)
            except FrameError as exc:
                self.bad_frames += 1
                self.last_error = str(exc)
                continue
            self.received += 1
            self.latest = g
            new = True
        b = GUIDANCE_BASE
        g = self.latest
        if g is not None:
            put_guidance(image, g.heading_deg, g.offset_cm, g.frame_counter, g.valid, new,
                         g.aim_distance_cm, g.quality_pct)
        else:
            image.V[b + 7] = 0
        image.set_word("V", b + 10, self.bad_frames)

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        pass

    def close(self) -> None:
        pass


def record(bus: can.BusABC, path: str, seconds: float, max_frames: int | None = None) -> int:
    """Record the traffic on ``bus`` for ``seconds`` to ``path`` (.asc or .blf, by its ending)
    with python-can's logger, or until ``max_frames`` frames are in; returns the number of
    frames."""
    import time

    n = 0
    end = time.monotonic() + seconds
    with can.Logger(path) as log:
        while time.monotonic() < end and (max_frames is None or n < max_frames):
            m = bus.recv(timeout=0.05)
            if m is not None:
                log(m)
                n += 1
    return n


def replay_log(path: str, bus: can.BusABC, realtime: bool = False) -> int:
    """Send the frames of an .asc/.blf log onto ``bus`` (with their timing if ``realtime``)."""
    reader = can.LogReader(path)
    frames = can.MessageSync(reader, timestamps=True) if realtime else reader
    n = 0
    for m in frames:
        bus.send(m)
        n += 1
    return n
