"""The link beyond the process: UDP transport, framing, vehicle services."""
