# The laws side by side under payload error: computed torque (13), DSMC (16) and the
# model-free DSMC (28) on the paper's scenario (config/paper.yaml). The nominal model of (13)
# and (16) keeps the 1 kg masses while the payload added at t = 6 s is drawn; every law sees
# the same 50 payloads.
#   dsmc_study config/studies/law_comparison.yaml --output out/law_comparison
study: law_comparison
description: >
  Laws (13), (16) and (28) with the same 50 payload draws after t = 6 s, the nominal model
  of (13) and (16) unchanged (1 kg, 1 kg).
base: ../paper.yaml
grid:
  dsmc_controller.law: [computed_torque, dsmc, model_free_dsmc]
monte_carlo:
  draws: 50
  seed: 13
  parameters:
    dsmc_plant.mass_change_m1: {uniform: [1.0, 2.5]}   # kg
    dsmc_plant.mass_change_m2: {uniform: [1.0, 2.0]}   # kg
metrics: [max_abs_error_after_change, rms_error_after_change, max_abs_error, rms_error,
          torque_total_variation, control_energy, max_abs_torque, iae]
chunk_size: 75
figures:
  - {kind: boxplot, metric: max_abs_error_after_change, by: dsmc_controller.law}
  - {kind: boxplot, metric: torque_total_variation, by: dsmc_controller.law}
  - {kind: scatter, metric: max_abs_error_after_change, x: dsmc_plant.mass_change_m1,
     by: dsmc_controller.law}
