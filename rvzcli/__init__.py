"""rvz: cooperative UAV-UGV rendezvous experiments over a MAVLink link."""

__version__ = "0.1.0"
