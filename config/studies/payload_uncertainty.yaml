# The paper's payload uncertainty (Section 6): the scenario of config/paper.yaml (law (28),
# Ts = 0.1 ms, Lambda = -0.4), with the masses after the change at t = 6 s drawn over a range
# instead of the paper's single m1 = 1.5 kg, m2 = 1.25 kg.
#   dsmc_study config/studies/payload_uncertainty.yaml --output out/payload_uncertainty
study: payload_uncertainty
description: >
  How large does the tracking error of the model-free DSMC (28) get when the payload added at
  t = 6 s is anywhere from nothing to 1.5 kg on link 1 and 1 kg on link 2?
base: ../paper.yaml
monte_carlo:
  draws: 200
  seed: 2026
  parameters:
    dsmc_plant.mass_change_m1: {uniform: [1.0, 2.5]}   # kg, the paper's 1.5 inside
    dsmc_plant.mass_change_m2: {uniform: [1.0, 2.0]}   # kg, the paper's 1.25 inside
metrics: [max_abs_error, rms_error, max_abs_error_after_change, rms_error_after_change,
          max_abs_torque, torque_total_variation, fraction_sigma_within_epsilon, ise, iae,
          itae, control_energy, reaching_time]
chunk_size: 100
figures:
  - {kind: histogram, metric: max_abs_error, title: 'payload_uncertainty: worst |e| over the
      200 payload draws (law (28), Ts = 0.1 ms)'}
  - {kind: scatter, metric: max_abs_error_after_change, x: dsmc_plant.mass_change_m2}
  - {kind: scatter, metric: max_abs_error_after_change, x: dsmc_plant.mass_change_m1}
  - {kind: scatter, metric: max_abs_torque, x: dsmc_plant.mass_change_m2}
