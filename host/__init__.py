"""The soft-PLC host: scan runtime, I/O drivers, device links and the command line."""

__version__ = "0.1.0"
