# Robustness at Ts = 1 ms (config/realtime.yaml: the paper's scenario at a ros2_control rate):
# Lambda by epsilon for the model-free DSMC (28), with the paper's switching gain
# eta_eq + eta_sm = 55 N m and with 100 N m, each cell run with the same 30 payloads after
# t = 6 s drawn over the range of payload_uncertainty.yaml. The heat maps show each cell's
# worst case. docs/studies.md runs this study end to end. It runs the paper's loop, without
# realtime.yaml's command_delay of 1 sample; without the `set` line it runs with it.
#   dsmc_study config/studies/ts1ms_robustness.yaml --output out/ts1ms_robustness
study: ts1ms_robustness
description: >
  Which Lambda and epsilon keep the tracking error bounded over the whole payload range
  (m1 1 to 2.5 kg, m2 1 to 2 kg after t = 6 s) at Ts = 1 ms, with the paper's switching gain
  and with a larger one?
base: ../realtime.yaml
set:
  dsmc_plant.command_delay: 0                                  # samples: the paper's loop
grid:
  dsmc_controller.eta_sm: [27.5, 72.5]                         # N m: eta_eq + eta_sm = 55, 100
  dsmc_controller.lambda: [-0.9, -0.7, -0.5, -0.4, -0.3, -0.2, -0.1, 0.0, 0.2, 0.5]
  dsmc_controller.epsilon: [0.01, 0.02, 0.03, 0.05, 0.1, 0.2]  # rad
monte_carlo:
  draws: 30
  seed: 1000
  parameters:
    dsmc_plant.mass_change_m1: {uniform: [1.0, 2.5]}   # kg
    dsmc_plant.mass_change_m2: {uniform: [1.0, 2.0]}   # kg
metrics: [max_abs_error, rms_error, max_abs_error_after_change, max_abs_torque,
          torque_total_variation, fraction_sigma_within_epsilon, reaching_time]
chunk_size: 300
figures:
  - {kind: heatmap, metric: max_abs_error, x: dsmc_controller.lambda,
     y: dsmc_controller.epsilon, panels: dsmc_controller.eta_sm, file: worst_error.png,
     title: 'ts1ms_robustness: worst max |e| [rad] over 30 payloads, law (28), Ts = 1 ms,
       eta_eq = 27.5 N m'}
  - {kind: heatmap, metric: max_abs_torque, x: dsmc_controller.lambda,
     y: dsmc_controller.epsilon, panels: dsmc_controller.eta_sm, file: worst_torque.png}
  - {kind: histogram, metric: max_abs_error, by: dsmc_controller.eta_sm}
