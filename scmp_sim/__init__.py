"""scmp-sim: everything that touches the outside world (CLI, files, experiments, benchmarks)."""

__version__ = "0.1.0"
