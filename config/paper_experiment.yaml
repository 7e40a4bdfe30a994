# The paper's experiment (Section 4.3, Fig. 4) in simulation: the prototype hanging at the
# stable point (-90°, 0°, 0°); θ3 follows a 20° sinusoid at 1 Hz for 2 s, then holds.
# Compare the leg controllers with `fwfr-takeoff compare paper_experiment`.
/**:
  ros__parameters:
    scenario:
      name: paper_experiment
      description: hanging point (-90°, 0°, 0°); θ3 20° sinusoid for 2 s, then hold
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
      duration: 4.0
    limits:
      torque: [0.6, 0.2]
    observer:
      zeta: 1.0
      omega: 40.0
      t_pole: 40.0
    controller:
      mode: adrc
      zeta: 1.0
      omega: 5.0
      fl_pole: 15.0
      lqr_q: 0.5
      lqr_r: 5.0
    trajectory:
      kind: sinusoid
      amplitude_deg: [20.0]
      frequency: 1.0
      sine_duration: 2.0
    metrics:
      fall_threshold_deg: 90.0
