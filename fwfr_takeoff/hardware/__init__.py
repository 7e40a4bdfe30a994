"""I/O with the robot: the serial link to the Nucleo, the firmware core, its emulator."""
