# The bird: n = 5 (two-link leg, body, two-link arm), balanced at an inverted point while
# the arm moves. Leg and body are the prototype's; the arm (upper arm 12 g / 60 mm,
# forearm 8 g / 50 mm) is an assumed, plausible micro-servo arm: no paper gives it.
/**:
  ros__parameters:
    scenario:
      name: bird5
      description: 5-link bird at an inverted point; the arm swings 30°/40° and back
    model:
      masses: [0.158, 0.025, 0.0285, 0.012, 0.008]
      lengths: [0.075, 0.125, 0.158, 0.06, 0.05]
      gravity: 9.81
    operating_point:
      theta1_deg: 110.0
      actuated_deg: [-37.8, -60.0, 30.0]
      theta2_guess_deg: -32.5
    timing:
      sample_period: 0.002
      substeps: 1
      duration: 5.0
    limits:
      torque: [0.6, 0.2, 0.1, 0.1]
    observer:                 # the gains of paper_sim: stable along the whole arm path
      zeta: 1.0               # (fwfr-takeoff analyze bird5); 80/80/15 was not
      omega: 130.0
      t_pole: 120.0
    controller:
      mode: adrc
      zeta: 1.0
      omega: 8.0
      fl_pole: 15.0
    trajectory:
      kind: moves
      times: [0.5, 2.5, 4.5]
      waypoints_deg: [-37.8, -60.0, 30.0,
                      -37.8, -30.0, 70.0,
                      -37.8, -60.0, 30.0]
      degree: 7
