# The paper's own experiment controllers (Sec. 4.3, Fig. 4), laid over a scenario and
# profile: `fwfr-takeoff compare paper_experiment --profile prototype,paper_controllers
# --modes none,lqr,adrc`. The ADRC on the paper's flat output with the experiment's gains
# and no prediction, the LQR with the paper's gain K (no integral action), the hip's
# feedback linearization with its double pole at -15 and no integral action.
/**:
  ros__parameters:
    flat_output:
      kind: paper
    observer:
      zeta: 1.0
      omega: 40.0
      t_pole: 40.0
    controller:
      zeta: 1.0
      omega: 5.0
      fl_pole: 15.0
      fl_integral: false
      delay_samples: 0
      # on (θ1δ, θ2δ, θ̇1, θ̇2), Γ2δ = -K x: the paper's K in this project's order and sign
      # (the fair discrete design has the same sign in every entry: docs)
      lqr_gain: [-0.5463, -0.0298, -0.007, 0.0755]
