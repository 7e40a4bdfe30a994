# A reading of the prototype laid over it (`--profile prototype,loop200`): "torque/current
# control at 200 Hz" (paper, Sec. 4.1) read as the whole control loop at 200 Hz, the
# encoders' 500 Hz oversampled by it; at 5 ms a cycle the frames at 230400 bit/s (1.43 ms)
# fit in one cycle, so a command acts one sample after its measurement (docs).
/**:
  ros__parameters:
    timing:
      sample_period: 0.005
    actuators:
      delay_samples: 1
    controller:
      delay_samples: 1
