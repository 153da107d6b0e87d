"""The world reaches compiled code by one pointer (rvzcli.engine.world_pointer): the same memory as
Python's arrays, one machine word per call, and borrowed arrays that a reference-counting function
may take without freeing anything."""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit

from conftest import scenario
from rvzcli.control import registry
from rvzcli.engine import tick as T
from rvzcli.engine.channel import Counters
from rvzcli.engine.layout import GlobalInts
from rvzcli.engine.loop import EngineRun
from rvzcli.engine.world_pointer import WorldPointer


@njit(cache=False)
def _read_and_write(w) -> float:  # type: ignore[no-untyped-def]
    w.ch.c[Counters.queued] += 1  # through the pointer (and a tuple inside it), into Python's array
    return w.vf[0, 4] + w.ch.c[Counters.queued]


@njit(cache=False)
def _counting(a: np.ndarray) -> float:  # reference counting on: takes and drops a borrowed array
    b = a
    return float(b.sum())


@njit(cache=False)
def _pass_to_counting(w) -> float:  # type: ignore[no-untyped-def]
    return _counting(w.gi)


def _world():  # type: ignore[no-untyped-def]
    return EngineRun(scenario(1), registry.get("consensus"), None, 10).world


def test_compiled_code_reads_and_writes_the_python_arrays():
    w = _world()
    assert isinstance(w._numba_type_, WorldPointer)
    w.vf[0, 4], w.ch.c[Counters.queued] = 2.0, 0
    assert _read_and_write(w) == 2.0 + 1.0
    assert w.ch.c[Counters.queued] == 1
    w.vf[0, 4] = 10.0  # and the other way
    assert _read_and_write(w) == 10.0 + 2.0
    for _ in range(1000):  # borrowed (meminfo NULL): counting them frees nothing, crashes nothing
        assert _pass_to_counting(w) == w.gi.sum()


def test_the_engine_world_is_one_pointer_wide():
    from numba.core.registry import cpu_target

    w = _world()
    model = cpu_target.target_context.data_model_manager[w._numba_type_]
    assert isinstance(model.get_argument_type(), ir.PointerType)  # not ~50 arrays' descriptors
    T.begin_tick(w, 0)  # the compiled phases take it
    assert w.gi[GlobalInts.packets] > 0
