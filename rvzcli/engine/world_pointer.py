"""A run's world handed to compiled code by one pointer instead of by value.

numba passes a tuple argument member by member: the world (about fifty arrays) became some 460
machine words pushed for every call of a compiled phase that takes it (`send`, `vehicle_report`,
...), and typing that tuple again for each call from Python cost about 7 us. A `WorldRef` keeps the
world's arrays as Python knows them (attribute access is passed to its namedtuple) and a copy of
their native descriptors (data pointer, shape, strides) in a buffer; compiled code receives the
buffer's address, typed `WorldPointer`, and reads `w.vf` as a load through it. The arrays are the
same memory either way.

The stored descriptors carry no reference count (meminfo NULL): the `WorldRef` owns the arrays for as
long as compiled code may read them, and a compiled function that does count references (a plug-in
that allocates) then counts nothing, as for any borrowed array.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np
from numba.core import cgutils, types
from numba.core.datamodel import models
from numba.core.extending import (
    NativeValue,
    infer_getattr,
    intrinsic,
    lower_getattr_generic,
    register_model,
    unbox,
)
from numba.core.imputils import impl_ret_borrowed
from numba.core.typing.templates import AttributeTemplate


class WorldPointer(types.Type):
    """The numba type of a world passed by reference: a pointer to its namedtuple's native data."""

    def __init__(self, tuple_type: types.NamedTuple) -> None:
        self.tuple_type = tuple_type
        super().__init__(name=f"WorldPointer({tuple_type})")


@register_model(WorldPointer)
class _WorldPointerModel(models.PrimitiveModel):
    def __init__(self, dmm: Any, fe_type: WorldPointer) -> None:
        super().__init__(dmm, fe_type, dmm.lookup(fe_type.tuple_type).get_data_type().as_pointer())


@infer_getattr
class _WorldPointerAttributes(AttributeTemplate):
    key = WorldPointer

    def generic_resolve(self, typ: WorldPointer, attr: str) -> types.Type | None:
        fields = typ.tuple_type.fields
        return typ.tuple_type.types[fields.index(attr)] if attr in fields else None


@lower_getattr_generic(WorldPointer)
def _world_getattr(context: Any, builder: Any, typ: WorldPointer, value: Any, attr: str) -> Any:
    """`w.name`: the one member loaded through the pointer."""
    index = typ.tuple_type.fields.index(attr)
    member = typ.tuple_type.types[index]
    loaded = context.data_model_manager[member].load_from_data_pointer(
        builder, cgutils.gep_inbounds(builder, value, 0, index))
    return impl_ret_borrowed(context, builder, member, loaded)


@unbox(WorldPointer)
def _unbox_world_pointer(typ: WorldPointer, obj: Any, c: Any) -> NativeValue:
    address = c.pyapi.object_getattr_string(obj, "address")
    pointer = c.builder.bitcast(c.pyapi.long_as_voidptr(address), c.context.get_value_type(typ))
    c.pyapi.decref(address)
    return NativeValue(pointer, is_error=c.pyapi.c_api_error())


def _without_counts(context: Any, builder: Any, typ: types.Type, value: Any) -> Any:
    """`value` with every array's meminfo NULL (recursively through tuples): borrowed descriptors."""
    if isinstance(typ, types.Array):
        array = context.make_array(typ)(context, builder, value)
        array.meminfo = cgutils.get_null_value(array.meminfo.type)
        return array._getvalue()
    if isinstance(typ, types.BaseTuple):
        for i, member in enumerate(typ.types):
            value = builder.insert_value(value, _without_counts(context, builder, member,
                                                                builder.extract_value(value, i)), i)
    return value


@intrinsic
def _store_world(typingctx: Any, buffer: types.Array, world: types.NamedTuple) -> Any:
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        model = context.data_model_manager[world]
        data = context.make_array(buffer)(context, builder, args[0]).data
        target = builder.bitcast(data, model.get_data_type().as_pointer())
        builder.store(model.as_data(builder, _without_counts(context, builder, world, args[1])), target)
        return context.get_dummy_value()

    return types.void(buffer, world), codegen


def _pin(buffer: np.ndarray, world: Any) -> None:
    _store_world(buffer, world)


# Cached on disk only for a tuple type every process can import (the engine's World): numba's cache
# index of a function lists every type it was compiled for, and a process that cannot import one of
# them cannot read the index.
_pin_cached, _pin_uncached = numba.njit(cache=True)(_pin), numba.njit(cache=False)(_pin)


def _native_size(tuple_type: types.NamedTuple) -> int:
    from numba.core.registry import cpu_target

    context = cpu_target.target_context
    return int(context.get_abi_sizeof(context.data_model_manager[tuple_type].get_data_type()))


def _array_kinds(value: Any) -> Any:
    """What numba's type of a tuple of arrays depends on: its class, and each array's dtype, rank,
    layout and flags (recursively)."""
    if isinstance(value, np.ndarray):
        f = value.flags
        return value.dtype, value.ndim, f.c_contiguous, f.f_contiguous, f.writeable, f.aligned
    return type(value), tuple(_array_kinds(v) for v in value)


_TYPES: dict[Any, tuple[WorldPointer, int]] = {}  # typing a world's ~50 arrays costs ~2 ms: once per kind


def _pointer_type(arrays: NamedTuple) -> tuple[WorldPointer, int]:
    """The WorldPointer type of `arrays` and the bytes of its native descriptors."""
    key = _array_kinds(arrays)
    if key not in _TYPES:
        tuple_type = numba.typeof(arrays)
        _TYPES[key] = WorldPointer(tuple_type), _native_size(tuple_type)
    return _TYPES[key]


class WorldRef:
    """A world's arrays (`arrays`, a namedtuple: Python reads `ref.vf` from it) with their native
    descriptors pinned in `_buffer` for compiled code (numba type `_numba_type_`, the attribute numba's
    dispatcher reads before anything else: a call from Python costs ~1 us, not ~6)."""

    def __init__(self, arrays: NamedTuple, *, importable: bool = False) -> None:
        """`importable`: the namedtuple's class is importable by every process (its pinning code is
        then cached on disk)."""
        self.arrays = arrays
        if numba.config.DISABLE_JIT:  # uncompiled, the rules read the arrays from Python (__getattr__)
            self.address = 0
            return
        self._numba_type_, size = _pointer_type(arrays)
        self._buffer = np.zeros(size, np.uint8)
        (_pin_cached if importable else _pin_uncached)(self._buffer, arrays)
        self.address = self._buffer.ctypes.data

    def __getattr__(self, name: str) -> Any:
        return getattr(self.arrays, name)


__all__ = ["WorldPointer", "WorldRef"]
