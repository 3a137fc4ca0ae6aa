"""Studies at scale: study files, their scenarios, running them in batches, their results.

`spec` reads and checks a study file (config/studies/*.yaml), `scenarios` makes its scenarios
(grid points x Monte Carlo draws, from a seed), `runner` runs them in chunks through the batch
simulator (dsmc_ros.core.batch), locally or on a Dask cluster, `output` writes results.csv and
summary.json, `figures` the figures. `dsmc_study` (dsmc_ros.cli.study) is the command;
docs/studies.md the guide. No rclpy here.
"""
