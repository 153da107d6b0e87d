"""The compiled engine: the whole loop of `rvzcli.sim` as one numba kernel per stretch of ticks.

`kernel.py` holds the compiled functions (plants, autopilots, controllers, virtual force, descent,
MAVLink 2 encoding and CRC-checked decoding, metrics); `engine.py` feeds them an experiment and
turns what they produce back into a `RunResult` and tlog records. The plain loop in `rvzcli.sim` is
the reference: the kernel computes the same expressions in the same order, so a run gives the same
packets, byte for byte, and the same metrics (tests/test_compiled.py checks both).
"""
