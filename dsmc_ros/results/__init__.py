"""Results of a run: metrics, trajectory.csv and metrics.json, and the paper's Figure 2."""
