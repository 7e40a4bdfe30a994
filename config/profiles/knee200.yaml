# A reading of the prototype laid over it (`--profile prototype,knee200`): "torque/current
# control at 200 Hz" (paper, Sec. 4.1) read as the knee's torque reference refreshed at
# 200 Hz (a 200 Hz PWM set value: the ESCON takes one duty cycle per period) while the loop
# runs at 500 Hz. The paper's LQR is unstable on the prototype under this reading (docs).
/**:
  ros__parameters:
    actuators:
      knee_rate: 200.0            # the knee takes a new reference at the first sample of each tick
