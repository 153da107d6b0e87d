"""Rich tables, figures and the telemetry tools (inspect, plot, replay)."""
