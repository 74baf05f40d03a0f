"""Signal phases of a junction: which of its movement signals (light groups) may be green together
without their paths through the junction crossing or merging."""

from __future__ import annotations

from shapely.geometry import LineString

from lbw.sim.town_types import Lane, LightGroup

CONFLICT_DISTANCE = 3.0  # [m] paths through a junction closer than this never share a green (parallel
# lanes are 3.5 m apart; opposing left turns that pass closer than 3 m would touch with tracking error)


def signal_phases(
    lanes: list[Lane], light_groups: list[LightGroup], groups: list[int]
) -> tuple[list[list[int]], list[tuple[int, int]]]:
    """Conflict-free signal phases over a junction's movement groups. Two groups of different
    approaches conflict when their paths come within ``CONFLICT_DISTANCE`` or merge into the
    same lane. Each phase starts from a group not yet served and takes, in order, every group
    compatible with all its members; phases are numbered in that order. Every approach is all
    red in at least one phase, so its crosswalk opens. Returns the phases and the conflicting
    pairs."""
    lines = {g: [LineString(lanes[c].points) for c in light_groups[g].connectors] for g in groups}
    exits = {g: {lanes[c].successors[0] for c in light_groups[g].connectors} for g in groups}

    def paths_conflict(g: int, h: int) -> bool:
        if light_groups[g].approach == light_groups[h].approach:
            return False
        if exits[g] & exits[h]:
            return True
        return any(a.distance(b) < CONFLICT_DISTANCE for a in lines[g] for b in lines[h])

    pairs = [(g, h) for g in groups for h in groups if g < h and paths_conflict(g, h)]
    conflicting = set(pairs) | {(h, g) for g, h in pairs}

    def conflict(g: int, h: int) -> bool:
        return (g, h) in conflicting

    phases: list[list[int]] = []  # each starts with the group it was built for
    served: set[int] = set()
    for g in groups:
        if g in served:
            continue
        phase = [g]
        for h in groups:
            if h not in phase and not any(conflict(h, m) for m in phase):
                phase.append(h)
        phases.append(phase)
        served.update(phase)
    # drop phases that serve no signal the others do not (they only lengthen the cycle)
    for phase in list(reversed(phases)):
        rest = [q for q in phases if q is not phase]
        if rest and all(any(g in q for q in rest) for g in phase):
            phases.remove(phase)
    # pedestrians cross an approach while all its signals are red: give each approach a phase
    # in which it is all red, taking it out of a phase that was not built for it
    approach = {g: light_groups[g].approach for g in groups}
    for a in sorted(set(approach.values())):
        if any(all(approach[g] != a for g in phase) for phase in phases):
            continue
        spare = [phase for phase in phases if approach[phase[0]] != a]
        if spare:
            spare[-1][:] = [g for g in spare[-1] if approach[g] != a]
    return [sorted(phase) for phase in phases], pairs
