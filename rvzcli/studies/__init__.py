"""Run directories, compare, sweeps, trade-off, benchmark."""
