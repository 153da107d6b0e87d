"""The one loop that owns time: per-vehicle state, ticks, metrics, termination."""
