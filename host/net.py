"""Small network helpers."""

from __future__ import annotations

import socket


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
    finally:
        s.close()


def bind_refusal(host: str, port: int) -> str | None:
    """The OS's reason ``host:port`` cannot be bound right now (``Address already in use``,
    ``Cannot assign requested address``), or None when it can: what a server library that
    says only "could not listen" leaves out. Binding sends nothing."""
    try:
        probe = socket.socket(socket.AF_INET6 if ":" in str(host) else socket.AF_INET)
    except OSError:
        return None
    try:
        probe.bind((host, port))
    except OSError as exc:
        return exc.strerror or str(exc)
    finally:
        probe.close()
    return None
