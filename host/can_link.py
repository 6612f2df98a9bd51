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
           "replay_log", "add_can_arguments", "bus_from_args", "check_can_args", "CONFIG_INTERFACE"]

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


CONFIG_INTERFACE = "config"   # --can-interface config: python-can's own configuration


def open_bus(interface: str = "virtual", channel: str = "fieldplc", bitrate: int | None = None,
             **kwargs) -> can.BusABC:
    """A python-can bus. ``interface="config"`` takes interface, channel and bitrate from
    python-can's own configuration (its config file, ~/.canrc or can.ini, and the environment
    variables CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE), the ones given here overriding it.
    ``udp_multicast`` is refused, however it is named: it sends through the default route, off
    this machine. A bus that cannot be opened raises ValueError with python-can's reason."""
    if interface == CONFIG_INTERFACE:
        from can.util import load_config
        given = {k: v for k, v in (("channel", channel), ("bitrate", bitrate)) if v}
        try:
            cfg = load_config(config=given)
        except can.CanError as exc:
            raise ValueError(f"python-can's configuration names no usable interface ({exc}); "
                             f"set CAN_INTERFACE or a config file, or give --can-interface")
        interface, channel = cfg["interface"], cfg.get("channel", channel)
        bitrate = cfg.get("bitrate", bitrate)
    if interface == "udp_multicast":
        raise ValueError("interface udp_multicast is refused: it sends off the machine; use "
                         "virtual (tests, simulation) or a real interface such as socketcan")
    if bitrate is not None:
        kwargs["bitrate"] = int(bitrate)
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ImportError) as exc:
        raise ValueError(f"CAN bus {interface}:{channel}: {exc}") from None


BITRATES = (10000, 20000, 50000, 83300, 100000, 125000, 250000, 500000, 750000, 1000000)


def add_can_arguments(parser, default_channel: str = "fieldplc") -> None:
    """The CAN options of every command that sends or receives CAN."""
    parser.add_argument("--can-interface", default="virtual",
                        help="python-can interface: virtual (default: the simulation's own "
                             "bus), socketcan, slcan, pcan, kvaser ..., or config (python-can's "
                             "config file and CAN_INTERFACE / CAN_CHANNEL / CAN_BITRATE)")
    parser.add_argument("--can-channel", default=None,
                        help=f"python-can channel (can0, /dev/ttyACM0 for slcan, PCAN_USBBUS1 "
                             f"...; default {default_channel} on virtual)")
    parser.add_argument("--can-bitrate", type=int, default=None, metavar="BIT_S",
                        help="CAN bit rate, e.g. 250000 (the DBC's bus; where the interface sets "
                             "it)")
    parser.set_defaults(can_default_channel=default_channel)


def check_can_args(args) -> None:
    """``add_can_arguments``' options, checked before anything opens; ValueError with why."""
    if args.can_bitrate is not None and args.can_bitrate not in BITRATES:
        raise ValueError(f"--can-bitrate {args.can_bitrate} is not a CAN bit rate "
                         f"({', '.join(str(b) for b in BITRATES)})")


def bus_from_args(args) -> can.BusABC:
    """The bus that ``add_can_arguments``' options name; ValueError with the reason."""
    check_can_args(args)
    channel = args.can_channel
    if channel is None and args.can_interface in ("virtual", CONFIG_INTERFACE):
        channel = args.can_default_channel if args.can_interface == "virtual" else None
    if channel is None and args.can_interface != CONFIG_INTERFACE:
        raise ValueError(f"--can-interface {args.can_interface} needs --can-channel")
    bus = open_bus(args.can_interface, channel, args.can_bitrate)
    args.can_channel = channel if channel is not None else "(python-can's configuration)"
    return bus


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

    def __init__(self, bus: can.BusABC, max_frames_per_scan: int = 64,
                 threaded: bool = False) -> None:
        self.bus = bus
        self.max_frames = max_frames_per_scan
        self.threaded = threaded
        self.received = 0
        self.bad_frames = 0
        self.other_frames = 0      # other ECUs' frames on a shared bus: not ours, not errors
        self.last_error = ""
        self._gid = load_dbc().get_message_by_name("GUIDANCE").frame_id
        self.latest: Guidance | None = None
        self._reader: can.BufferedReader | None = None
        self._notifier: can.Notifier | None = None

    def open(self, image: ProcessImage) -> None:
        if self.threaded:
            # a real adapter: a thread of python-can's reads the bus (an SLCAN adapter's serial
            # read waits for its timeout), the scan only takes what it has queued. A shared
            # bus (a tractor's) carries other ECUs' traffic: only the GUIDANCE ID is let
            # through, by the adapter where it filters, else by python-can in that thread, so
            # the queue holds guidance alone and never falls behind it
            self.bus.set_filters([{"can_id": self._gid, "can_mask": 0x7FF,
                                   "extended": False}])
            self._reader = can.BufferedReader()
            self._notifier = can.Notifier(self.bus, [self._reader], timeout=0.05)

    def _next(self):
        if self._reader is not None:
            return self._reader.get_message(timeout=0.0)
        return self.bus.recv(timeout=0.0)

    def read_inputs(self, image: ProcessImage, now_ms: int) -> None:
        new = False
        ours = 0
        # (another ECU's frame costs an ID compare: many more of them may go by in a scan)
        for _ in range(16 * self.max_frames):
            if ours >= self.max_frames:
                break
            frame = self._next()
            if frame is None:
                break
            if not frame.is_error_frame and (frame.arbitration_id != self._gid or
                                             frame.is_extended_id):
                self.other_frames += 1
                continue
            ours += 1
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

    def summary(self) -> dict:
        """Frames received and refused, and why the last one was refused."""
        return {"received": self.received, "bad_frames": self.bad_frames,
                "other_frames": self.other_frames, "last_error": self.last_error}

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        pass

    def close(self) -> None:
        if self._notifier is not None:
            self._notifier.stop()
            self._notifier = None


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
