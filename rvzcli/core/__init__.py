"""Value types, errors and frames: what every layer shares (imports nothing else of rvz)."""
