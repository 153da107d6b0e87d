"""The MAVLink messages the engine writes and reads, with their value layouts derived from
pymavlink's definitions (rvzcli.link.wire): `Lpn.x` is the index of LOCAL_POSITION_NED's x in the
values a packet encodes from or decodes into."""

from __future__ import annotations

from enum import IntEnum

from rvzcli.link import wire


def _values(name: str) -> tuple[wire.MessageLayout, type[IntEnum]]:
    message = wire.layout_by_name(name)
    fields = [(field, message.index(field)) for field in message.field_names]
    return message, IntEnum(f"{name.title().replace('_', '')}Values", fields)  # type: ignore[return-value]


HEARTBEAT, Hb = _values("HEARTBEAT")
LOCAL_POSITION_NED, Lpn = _values("LOCAL_POSITION_NED")
ATTITUDE, Att = _values("ATTITUDE")
GLOBAL_POSITION_INT, Gpi = _values("GLOBAL_POSITION_INT")
SET_POSITION_TARGET_LOCAL_NED, Spt = _values("SET_POSITION_TARGET_LOCAL_NED")
STATUSTEXT, Text = _values("STATUSTEXT")

MAX_VALUES = max(m.n_values for m in (HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT,
                                      SET_POSITION_TARGET_LOCAL_NED, STATUSTEXT))
MAX_PACKET = 280  # a MAVLink 2 packet with signature
