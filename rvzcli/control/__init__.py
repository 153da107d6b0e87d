"""Rendezvous controllers. They know the vehicles only through the telemetry they receive over the
link (`Telemetry`, decoded from LOCAL_POSITION_NED) and answer with `Command`s, which the link sends
as SET_POSITION_TARGET_LOCAL_NED."""
