"""Studies: the paper's experiments (runs, metrics, report, figures) and the benchmarks."""
