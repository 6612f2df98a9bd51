"""The simulated world and devices, plugged into the runtime as I/O drivers."""
