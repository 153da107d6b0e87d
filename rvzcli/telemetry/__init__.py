"""Tools over a run's record, the tlog: read it (pymavlink's own reader), summarise it, plot the
paper's figures from it, replay it to a ground station."""
