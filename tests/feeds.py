"""Small helpers shared by the tests that feed plc/ directly (no simulator behind them)."""


def raw_for_mm(d_mm: float) -> int:
    """The AIW value formula (1) reads as ``d_mm`` (d_cm = 0.0007239 raw + 8.005)."""
    return round((d_mm / 10.0 - 8.005) / 0.0007239)
