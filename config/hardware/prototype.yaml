# The serial bridge to the prototype's Nucleo (firmware/PROTOCOL.md): the plant node's
# parameters for backend serial. `fwfr-takeoff run SCENARIO --hardware PORT` uses this
# file (or --bridge-config FILE); the Nucleo emulator mounts its sensors by the same
# calibration, so `nucleo-emulator` and the bridge agree out of the box.
#
# Calibrate on the bench with `fwfr-takeoff bringup PORT` (docs, "From the simulator to the
# bench", step 3), or by hand: hold each joint at
# θ = 0 and read its counts (offsets); turn it by a known angle for the sign (directions);
# the hip potentiometer's scale from two known angles.
/plant:
  ros__parameters:
    serial:
      baud: 230400
      handshake_s: 2.0
      stale_s: 0.2
      # the kernel's tty workers under SCHED_FIFO while the bridge runs (0: left alone); on
      # a busy PC, 45 (above the graph's 40) kept the answers on their cycle (docs)
      tty_worker_priority: 0
    calibration:
      offsets: [8192.0, 8192.0, 2048.0]        # counts at θ = 0 (θ1, θ2: AS5047; θ3: ADC)
      scales: [0.00038349519697141, 0.00038349519697141, 0.0015339807878856]   # 2π/2¹⁴, 2π/2¹²
      directions: [1.0, 1.0, 1.0]
      torque_gains: [1.0, 1.0]                # N·m sent per N·m commanded (knee, hip)
