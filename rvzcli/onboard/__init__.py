"""Each vehicle's onboard layer: plant state plus the autopilot that turns a held setpoint into
plant inputs (feedback linearisation and, for the UAV, the inner attitude loop)."""
