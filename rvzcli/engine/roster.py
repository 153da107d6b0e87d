"""Who is who in a run: the vehicles' indices, the pairs, and every controller role instance with
the vehicles it hears and commands (rvzcli.control.base: Role, GROUPS, PER, RoleInstance).

Vehicles: the UAVs 0 .. A - 1 in the file's order, then the UGVs in `Experiment.ugv_order` (those
that UAVs land on in the order of their first UAV, then the others). Pair p is UAV p and the UGV
it lands on. Role instances are made pair by pair, in the plug-in's role order (a UGV's instance
with its first pair, a fleet's with pair 1), then those of UGVs no UAV lands on: with one UAV per
UGV this is the order of the pairs, as it always was.
"""

from __future__ import annotations

from dataclasses import dataclass

from rvzcli.config.experiment import Experiment
from rvzcli.control.base import ControllerPlugin, Role, RoleInstance


@dataclass(frozen=True, slots=True)
class Roster:
    uavs: int  # A
    ugv_of: tuple[int, ...]  # per pair (= per UAV), the vehicle index of its UGV
    carried: dict[int, tuple[int, ...]]  # UGV vehicle index -> the UAVs landing on it
    neighbours: dict[int, tuple[int, ...]]  # UGV vehicle index -> its ugv_graph neighbours
    avoid: bool  # vehicles avoid each other: "others" is every vehicle but the exempt

    @property
    def vehicles(self) -> int:
        return self.uavs + len(self.carried)

    def group(self, name: str, uav: int, ugv: int, own: tuple[int, ...]) -> tuple[int, ...]:
        """The vehicles of group `name` for an instance with that UAV and UGV (-1: none); `own`: its
        own vehicles (those it commands), which with their partners are not among its "others"."""
        ugvs = tuple(range(self.uavs, self.vehicles))
        if name == "uav":
            return (uav,) if uav >= 0 else ()
        if name == "ugv":
            return (ugv,) if ugv >= 0 else ()
        if name == "carried":
            return self.carried.get(ugv, ())
        if name == "neighbours":
            return self.neighbours.get(ugv, ())
        if name == "uavs":
            return tuple(range(self.uavs))
        if name == "ugvs":
            return ugvs
        if not self.avoid:  # "others"
            return ()
        exempt = set(own)
        for v in own:
            exempt.update(self.carried.get(v, ()) if v >= self.uavs else (self.ugv_of[v],))
        return tuple(v for v in range(self.vehicles) if v not in exempt)


def roster(exp: Experiment) -> Roster:
    order = [g.system_id for g in exp.ugv_order]
    a = len(exp.uavs)
    index = {sysid: a + j for j, sysid in enumerate(order)}
    ugv_of = tuple(index[u.lands_on] for u in exp.uavs)
    carried = {v: tuple(p for p in range(a) if ugv_of[p] == v) for v in index.values()}
    neighbours: dict[int, list[int]] = {v: [] for v in index.values()}
    for x, y in exp.consensus.ugv_graph:
        for s, t in ((x, y), (y, x)):
            if index[t] not in neighbours[index[s]]:
                neighbours[index[s]].append(index[t])
    return Roster(a, ugv_of, carried, {v: tuple(sorted(n)) for v, n in neighbours.items()},
                  exp.avoidance.vehicle_safe_distance_m > 0)


def instances(exp: Experiment, plugin: ControllerPlugin | None, r: Roster) -> list[tuple[RoleInstance, int]]:
    """Every role instance of the run, in order, with the system id it speaks as."""
    out: list[tuple[RoleInstance, int]] = []
    roles = plugin.roles if plugin is not None else ()
    first_pair = {v: ps[0] for v, ps in r.carried.items() if ps}
    for p in range(r.uavs):
        g = r.ugv_of[p]
        for k, role in enumerate(roles):
            per = role.instances
            if (per == "ugv" and first_pair[g] != p) or (per == "fleet" and p != 0):
                continue
            uav = -1 if per == "fleet" else p  # a UGV's: its first UAV
            ugv = -1 if per == "fleet" else g
            out.append((_instance(k, role, p, uav, ugv, r), _speaks_as(exp, role, p, ugv, r)))
    for g, ps in r.carried.items():
        if not ps:
            for k, role in enumerate(roles):
                if role.instances == "ugv":
                    out.append((_instance(k, role, -1, -1, g, r), _speaks_as(exp, role, -1, g, r)))
    return out


def _instance(k: int, role: Role, pair: int, uav: int, ugv: int, r: Roster) -> RoleInstance:
    commanded = tuple(v for name in role.commands for v in r.group(name, uav, ugv, ()))
    heard: list[int] = []
    groups = {}
    for name in role.hears:
        vehicles = r.group(name, uav, ugv, commanded)
        groups[name] = (len(heard), len(vehicles))
        heard += vehicles
    return RoleInstance(k, pair, uav, ugv, tuple(heard), commanded, groups)


def _speaks_as(exp: Experiment, role: Role, pair: int, ugv: int, r: Roster) -> int:
    if role.speaks_as == "ugv":
        return exp.ugv_controller_id(ugv - r.uavs)
    return int(getattr(exp.controller_ids(max(pair, 0)), role.speaks_as))
