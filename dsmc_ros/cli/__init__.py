"""Command-line tools: thin layers over the library (dsmc_sim, dsmc_analyze, dsmc_bringup, ...)."""
