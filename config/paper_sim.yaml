# The paper's simulation (Section 4.2, Fig. 3): the prototype balanced at the inverted
# point while the hip moves. θ2 is solved for the equilibrium (the paper's -32.5° is not
# one: the passive joint would need -5.0 mN·m there). The gains differ from the paper's
# (ωo = To = 40, ωc = 25), which make this loop unstable: these are stable in the analysis
# of the whole loop at every hip posture of the move (docs, "Deviations").
/**:
  ros__parameters:
    scenario:
      name: paper_sim
      description: inverted point (110°, θ2 solved, -37.8°); hip moves 20° and back by Bezier rest-to-rest moves
    model:
      masses: [0.158, 0.025, 0.0285]
      lengths: [0.075, 0.125, 0.158]
      gravity: 9.81
    operating_point:
      theta1_deg: 110.0
      actuated_deg: [-37.8]
      theta2_guess_deg: -32.5
    timing:
      sample_period: 0.002
      substeps: 1
      duration: 5.0
    limits:
      torque: [0.6, 0.2]
    observer:
      zeta: 1.0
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
      waypoints_deg: [-37.8, -17.8, -37.8]
      degree: 7
