# The prototype of the paper (Sec. 4.1) as the controller meets it: its sensors, its link
# to the PC, its actuators, and the leg controller that balances under those conditions.
# Lay it over any scenario: `fwfr-takeoff simulate paper_sim --profile prototype` (and run,
# compare, analyze, montecarlo; nodes take the parameter `profile:=prototype`).
# Each value's evidence (the paper's words, the parts' datasheets, the readings the paper
# allows and which of them its experiment is consistent with): docs, "The prototype
# profile, from the evidence". Other readings lay over this one: prototype,knee200 and
# prototype,loop200.
/**:
  ros__parameters:
    sensors:
      encoder_bits: 14            # AMS AS5047 on θ1 and θ2, 14 bit per turn over SPI
      hip_bits: 12                # Murata SV01 potentiometer on the STM32's 12-bit ADC
      noise_std_deg: 0.03         # transition noise of AMS magnetic encoders, 0.03-0.06° rms
      delay_samples: 0            # the frame leaves the Nucleo in the sample it was read
      velocity: difference        # the Nucleo sends angles only
      velocity_cutoff_hz: 50.0
    actuators:
      # a command computed from sample k acts from sample k+2: at 230400 bit/s a STATE and a
      # COMMAND take 1.43 ms of the 2 ms cycle on the wire (plus the ST-LINK's USB), so an
      # answer cannot be counted on within one cycle; the Nucleo applies each command exactly
      # this many cycles after its sample (firmware/PROTOCOL.md, answer_cycles)
      delay_samples: 2
      # the ESCON 36/3's PI current loop runs at 53.6 kHz and takes its set value as PWM
      # of 10 Hz-5 kHz: the knee torque follows each 500 Hz command within the sample
      # (the paper's LQR is stable on the prototype only so; knee200 is the other reading)
      knee_rate: 0.0
      hip_backlash_deg: 2.0       # "clearance (around 2 degrees)" of the hip servo (paper)
      hip_backlash_speed_dps: 300.0   # micro-servo no-load speed class
    flat_output:
      kind: momentum              # the ADRC's flat output whose ÿ the angles give (docs)
    observer:
      noise_std_deg: 0.03         # the encoders' noise above
      # the ADRC's gains below and these two random walks: `fwfr-takeoff tune paper_sim
      # --profile prototype --mode adrc --vary masses=5% --vary lengths=5%` (trial 38 of 50,
      # search seed 0; docs, Studies: kept within 12° 98.4 % of 500 robots of an unseen
      # seed against 95.0 % with the gains before, 71.4 % against 65.8 % at ±10 %)
      disturbance_std: 2.8244345558610444
      bias_std: 0.00036114489369532535
    controller:
      mode: adrc                  # docs, "Control on the prototype": why, with numbers
      omega: 10.770217200749247   # ωc (6 before the search; see the observer above)
      zeta: 1.9834169836679072    # ζc (1 before)
      delay_samples: 2            # the actuation delay above, compensated by prediction
      # the hip's tracking: stiff for the clearance and the model error, not so stiff that
      # the two samples of delay make it ring (40 did with one more sample: docs). The
      # ADRC's gain search chose 20.4; 30 keeps the same shares within 12° (98.4 % and
      # 71.4 % of seed 1000's robots at ±5 % and ±10 %), and this pole is also the LQG's
      fl_pole: 30.0
      fl_integral: true           # a wrong model leaves no steady hip error
