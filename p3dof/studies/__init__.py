"""Studies over many runs: the benchmark report and cueing tuning."""
