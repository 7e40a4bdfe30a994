# Excitation for identifying the robot from its own logs: the prototype hanging at its
# stable point (-90°, 0°, 0°), which is safe, the hip driven through a sum of six sines
# (0.2-3.1 Hz, 4° each, signed for the lowest peak) for 40 s while the leg controller balances,
# and a sum of eight sines (0.3-7.9 Hz, 10 mN·m each) added to the knee's torque: a knee torque
# that is all feedback of the state biases the identification (docs, "Identify the robot").
# The logged angles and applied torques are what `fwfr-takeoff identify` takes. Run it like
# any scenario: `fwfr-takeoff simulate excitation [--profile prototype] -o excitation.mcap`,
# `fwfr-takeoff run excitation --hardware PORT` (docs, "Identify the robot").
/**:
  ros__parameters:
    scenario:
      name: excitation
      description: hanging point (-90°, 0°, 0°); θ3 a sum of six sines and a knee torque dither for 40 s, then hold
    model:
      masses: [0.158, 0.025, 0.0285]
      lengths: [0.075, 0.125, 0.158]
      gravity: 9.81
    operating_point:
      theta1_deg: -90.0
      actuated_deg: [0.0]
      theta2_guess_deg: 0.0
    timing:
      sample_period: 0.002
      substeps: 1
      duration: 41.0
    limits:
      torque: [0.6, 0.2]
    controller:
      mode: adrc
      zeta: 1.0
      omega: 5.0
      fl_pole: 15.0
      # 3 mN·m until the prototype's ADRC got its searched gains, which hold the leg
      # stiffer: identify-study (20 robots, seed 0) then found the base parameters within
      # 3.8 % instead of 0.5 %; at 10 mN·m (1.7 % of the knee's limit) within 1.6 %
      knee_dither_torque: 0.01
      knee_dither_frequencies: [0.3, 0.7, 1.1, 1.7, 2.6, 3.7, 5.3, 7.9]
      knee_dither_duration: 40.0
    trajectory:
      kind: multisine
      amplitude_deg: [4.0]
      frequencies: [0.2, 0.45, 0.8, 1.3, 2.0, 3.1]
      sine_duration: 40.0
    metrics:
      fall_threshold_deg: 90.0
