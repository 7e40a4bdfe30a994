"""The serial protocol to the Nucleo, calibration and the command-hold policy (no I/O)."""
