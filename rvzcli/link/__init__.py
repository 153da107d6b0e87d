"""The MAVLink link: the only place packets are made, read, timestamped and logged, and the only
place the paper frame (ENU, z up) meets the wire frame (NED)."""
