"""Office routines walked by JuPedSim agents on a floor plan.

Each person has a home desk in a room, sits there for long spells, and stands up to visit
other rooms (a colleague's office, a lab, the corridor), to attend scheduled meetings in the
large rooms, and to arrive and leave at an entrance. Walking is simulated with JuPedSim's
collision-free speed model (Tordeux et al. 2016) — every walking person in one simulation, so
people meet and avoid each other in corridors and doorways. A person who sits or stands still
is taken out of the simulation and observed analytically; they are put back when they leave.
Each trip is a journey to an exit stage at the destination: JuPedSim routes the agent through
its navigation mesh of the walkable polygon and removes it on arrival.
"""

from __future__ import annotations

import heapq
import math
import re
from dataclasses import dataclass, field
from typing import Any

import jupedsim as jps
import numpy as np
import numpy.typing as npt
import shapely
import shapely.ops

from treadmap.errors import InputError
from treadmap.simulate.geometry import Rooms, Walkable
from treadmap.simulate.sensor import Track

DAY_S = 86400.0
#: A person the simulation loses (blocked for good) reappears at the destination after this
#: many seconds without sightings: longer than the linkage time LT, so no link jumps a wall.
TELEPORT_GAP_S = 10.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Routine:
    """Parameters of the office routine and of the walking model.

    Durations are seconds. For short runs the arrival spread and the mean desk dwell are
    capped at a tenth and a quarter of the simulated day, so that short runs still move.
    """

    speed_min: float = 1.0
    speed_max: float = 1.4
    radius_m: float = 0.05
    clearance_m: float = 0.2
    passage_m: float = 0.3
    place_margin_m: float = 0.15
    arrival_spread_s: float = 1800.0
    desk_dwell_mean_s: float = 2400.0
    desk_dwell_min_s: float = 120.0
    visit_dwell_min_s: float = 60.0
    visit_dwell_max_s: float = 600.0
    chain_visit_prob: float = 0.25
    colleague_visit_prob: float = 0.5
    meetings_per_hour: float = 0.4
    meeting_min_s: float = 1200.0
    meeting_max_s: float = 3600.0
    meeting_size_min: int = 2
    meeting_size_max: int = 6
    meeting_lead_s: float = 90.0
    seat_reach_m: float = 0.7
    desk_area_m2: float = 8.0
    max_walk_s: float = 600.0
    route_inset_m: float = 0.08
    route_open_m: float = 0.1
    corner_m: float = 0.3
    arrive_m: float = 0.15
    stall_s: float = 15.0
    stall_m: float = 0.3
    max_resumes: int = 4
    simplify_px: float = 1.5
    dt: float = 0.1
    record_steps: int = 1
    model: str = "cfsm"


@dataclass(slots=True)
class Layout:
    """Places people go to: desks, visit points, meeting seats, the entrance (metres)."""

    places: list[tuple[float, float]]
    place_room: list[int]
    desks: list[int]
    visit_points: dict[int, list[int]]
    meeting_rooms: list[int]
    meeting_seats: dict[int, list[int]]
    entrance: int


def _room_pixels(
    rooms: Rooms, ok: npt.NDArray[np.bool_]
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    from scipy import ndimage as ndi

    for i, sl in enumerate(ndi.find_objects(rooms.labels), start=1):
        if sl is None:
            continue
        sub = (rooms.labels[sl] == i) & ok[sl]
        rr, cc = np.nonzero(sub)
        if len(rr):
            out[i] = (rr + sl[0].start, cc + sl[1].start)
    return out


def _spread_points(
    rr: np.ndarray,
    cc: np.ndarray,
    k: int,
    sep_px: float,
    priority: npt.NDArray[np.float32],
    taken: list[tuple[int, int]] | None = None,
) -> list[tuple[int, int]]:
    """Up to ``k`` random pixels at least ``sep_px`` apart, and that far from the pixels
    *taken* already (greedy over a random order).

    The order is *priority* (a random value per plan pixel) at each pixel, not a permutation
    of the candidates: an edit to the plan elsewhere (a door closed, a table moved) leaves the
    choice among the pixels it did not touch as it was.
    """
    order = np.lexsort((cc, rr, priority[rr, cc]))[:4000]
    chosen: list[tuple[int, int]] = list(taken or [])
    start = len(chosen)
    for j in order:
        r, c = int(rr[j]), int(cc[j])
        if all((r - a) ** 2 + (c - b) ** 2 >= sep_px * sep_px for a, b in chosen):
            chosen.append((r, c))
            if len(chosen) - start >= k:
                break
    return chosen[start:]


def build_layout(
    walk: Walkable,
    rooms: Rooms,
    plan_free: npt.NDArray[np.bool_],
    *,
    people: int,
    routine: Routine,
    rng: np.random.Generator,
) -> Layout:
    """Choose desks, visit points, meeting seats and the entrance.

    Desks are walkable points 0.4–0.9 m from an obstacle (beside furniture or a wall) in the
    rooms other than the hub (corridor), about one per ``desk_area_m2``; meeting places are the
    largest rooms, and their seats lie within ``seat_reach_m`` of the furniture in them (the
    table people meet at) where the ground truth tells furniture from walls. Every place lies
    at least ``place_margin_m`` inside the walkable area.
    """
    from scipy import ndimage as ndi

    res = walk.resolution
    rows_total = walk.mask.shape[0]
    ok = walk.mask & (walk.depth_m >= routine.place_margin_m)
    rr_ok, cc_ok = np.nonzero(ok)
    ok[rr_ok, cc_ok] = walk.routable(rr_ok, cc_ok)
    pix = _room_pixels(rooms, ok)
    if not pix:
        raise InputError("floor plan: no room is reachable in the walkable area")
    obstacle_dist = ndi.distance_transform_edt(plan_free) * res
    # a draw of the plan's size per kind of place, so that the same staff keeps its places
    # when the plan is edited, and desks, visit points and seats are picked independently
    desk_order, visit_order, seat_order, entrance_order = (
        rng.random(plan_free.shape, dtype=np.float32) for _ in range(4))
    places: list[tuple[float, float]] = []
    place_room: list[int] = []

    def add(room: int, rc: tuple[int, int]) -> int:
        r, c = rc
        places.append(((c + 0.5) * res, (rows_total - r - 0.5) * res))
        place_room.append(room)
        return len(places) - 1

    ids = sorted(pix)
    hub = rooms.hub if rooms.hub in pix else max(ids, key=lambda i: len(pix[i][0]))
    others = [i for i in ids if i != hub and rooms.area_m2[i] >= 4.0]
    if not others:
        others = [i for i in ids if i != hub] or [hub]
    by_area = sorted(others, key=lambda i: (-rooms.area_m2[i], i))
    n_meet = min(3, max(1, round(len(others) / 8)))
    meeting_rooms = [i for i in by_area[:n_meet] if rooms.area_m2[i] >= 12.0] or by_area[:1]
    # small buildings: meeting rooms are offices too
    offices = [i for i in others if i not in meeting_rooms] if len(others) > 3 else list(others)
    offices = offices or others
    # desk slots: spread people over offices, at most one per desk_area_m2 (then double up)
    cap = {i: max(1, int(rooms.area_m2[i] // routine.desk_area_m2)) for i in offices}
    order = [int(i) for i in rng.permutation(offices)]
    assigned: list[int] = []
    load = dict.fromkeys(offices, 0)
    while len(assigned) < people:
        progressed = False
        for i in order:
            if len(assigned) >= people:
                break
            if load[i] < cap[i] or all(load[j] >= cap[j] for j in offices):
                assigned.append(i)
                load[i] += 1
                progressed = True
        if not progressed:  # pragma: no cover - the all() clause always lets one through
            break
    desks: list[int] = [0] * people
    for room in offices:
        who = [p for p, r in enumerate(assigned) if r == room]
        if not who:
            continue
        rr, cc = pix[room]
        near = (obstacle_dist[rr, cc] >= 0.4) & (obstacle_dist[rr, cc] <= 0.9)
        if near.sum() >= len(who):
            rr, cc = rr[near], cc[near]
        pts = _spread_points(rr, cc, len(who), 1.0 / res, desk_order)
        # more people than desks 1 m apart: closer desks, then people share them
        for sep in (0.5, 0.25, 0.125):
            if len(pts) < len(who):
                pts += _spread_points(rr, cc, len(who) - len(pts), sep / res, desk_order, pts)
        pts += [pts[q % len(pts)] for q in range(len(who) - len(pts))]
        for p, rc in zip(who, pts, strict=False):
            desks[p] = add(room, rc)
    visit_points: dict[int, list[int]] = {}
    for room in ids:
        rr, cc = pix[room]
        spots = _spread_points(rr, cc, 3, 1.0 / res, visit_order)
        visit_points[room] = [add(room, rc) for rc in spots]
    meeting_seats: dict[int, list[int]] = {}
    # people meet at the room's table: seats are taken beside furniture (an obstacle inside a
    # room of the ground truth) first, then anywhere in the room
    furniture = (rooms.labels > 0) & ~plan_free
    furniture_dist = (ndi.distance_transform_edt(~furniture) * res if furniture.any()
                      else np.full(plan_free.shape, np.inf))
    n_seats = routine.meeting_size_max + 2
    for room in meeting_rooms:
        rr, cc = pix[room]
        near = furniture_dist[rr, cc] <= routine.seat_reach_m
        seats = _spread_points(rr[near], cc[near], n_seats, 0.8 / res, seat_order)
        if len(seats) < n_seats:
            seats += _spread_points(rr, cc, n_seats - len(seats), 0.8 / res, seat_order, seats)
        meeting_seats[room] = [add(room, rc) for rc in seats]
    rr, cc = pix[hub]
    entrance = add(hub, _spread_points(rr, cc, 1, 0.0, entrance_order)[0])
    return Layout(places, place_room, desks, visit_points, meeting_rooms, meeting_seats, entrance)


@dataclass(slots=True)
class _Meeting:
    t0: float
    t1: float
    room: int
    seats: dict[int, int]


@dataclass(slots=True)
class _Person:
    idx: int
    rng: np.random.Generator
    speed: float
    desk: int
    arrive: float
    leave: float
    meetings: list[_Meeting] = field(default_factory=list)
    place: int = -1
    purpose: str = "out"
    dest: int = -1
    dest_purpose: str = ""
    dwell_start: float = 0.0
    dwell_seated: bool = False
    meeting: _Meeting | None = None
    walk_started: float = 0.0
    tries: int = 0
    prog_t: float = 0.0
    prog_xy: tuple[float, float] = (0.0, 0.0)
    resume_xy: tuple[float, float] | None = None
    resume_at: tuple[float, float] | None = None
    route: list[tuple[float, float]] = field(default_factory=list)
    leg: int = 0
    arrived: bool = False
    resumes: int = 0
    pausing: bool = False
    # the track under construction
    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    s: list[bool] = field(default_factory=list)
    starts: list[float] = field(default_factory=list)
    ends: list[float] = field(default_factory=list)
    rooms_visited: set[int] = field(default_factory=set)

    def vertex(self, t: float, xy: tuple[float, float], seated: bool) -> None:
        self.t.append(t)
        self.x.append(xy[0])
        self.y.append(xy[1])
        self.s.append(seated)

    def track(self) -> Track:
        return Track(
            t=np.asarray(self.t, dtype=np.float64),
            x=np.asarray(self.x, dtype=np.float64),
            y=np.asarray(self.y, dtype=np.float64),
            seated=np.asarray(self.s, dtype=bool),
            piece_start=np.asarray(self.starts, dtype=np.float64),
            piece_end=np.asarray(self.ends, dtype=np.float64),
        )


@dataclass(slots=True)
class DayStats:
    """Counters of one simulated day."""

    trips: int = 0
    stuck: int = 0
    walking_s: float = 0.0
    retries: int = 0
    stalls: int = 0
    recoveries: int = 0


MODELS = ("cfsm", "avm", "sfm", "gcfm")


def _model(name: str) -> Any:
    """The JuPedSim operational model named ``name`` (seeded where the model is stochastic)."""
    if name == "cfsm":
        return jps.CollisionFreeSpeedModel()
    if name == "avm":
        return jps.AnticipationVelocityModel(rng_seed=1)
    if name == "sfm":
        return jps.SocialForceModel()
    if name == "gcfm":
        return jps.GeneralizedCentrifugalForceModel()
    raise InputError(f"unknown pedestrian model {name!r} (one of {', '.join(MODELS)})")


def _agent_parameters(name: str, **kw: Any) -> Any:
    if name == "cfsm":
        return jps.CollisionFreeSpeedModelAgentParameters(**kw)
    if name == "avm":
        return jps.AnticipationVelocityModelAgentParameters(**kw)
    if name == "sfm":
        return jps.SocialForceModelAgentParameters(**kw)
    kw["v0"] = kw.pop("desired_speed")
    kw.pop("radius")
    return jps.GeneralizedCentrifugalForceModelAgentParameters(**kw)


class Engine:
    """One JuPedSim simulation on a walkable polygon; agents steered along shortest paths.

    Paths are JuPedSim navigation-mesh shortest paths (:class:`jupedsim.RoutingEngine`) on the
    walkable polygon inset by ``route_inset_m``, so that every corner of a path lies inside
    the area a body centre can reach; agents follow them through a direct-steering stage
    (target = next corner), with JuPedSim's operational model resolving encounters.
    """

    def __init__(self, walk: Walkable, layout: Layout, routine: Routine) -> None:
        self.walk = walk
        self.layout = layout
        self.routine = routine
        self.sim = jps.Simulation(model=_model(routine.model), geometry=walk.polygon, dt=routine.dt)
        self._inside = walk.polygon
        shapely.prepare(self._inside)
        self._inner = walk.polygon.buffer(-0.08)
        self._route_poly = walk.route
        self.router = jps.RoutingEngine(self._route_poly)
        # JuPedSim's own view of the walkable area (its triangulation may differ from shapely's)
        self._sim_area = jps.RoutingEngine(walk.polygon)
        self.stage = self.sim.add_direct_steering_stage()
        self.journey = self.sim.add_journey(jps.JourneyDescription([self.stage]))
        self._events: list[tuple[float, int, int]] = []
        self._seq = 0

    def path(self, a: tuple[float, float], b: tuple[float, float]) -> list[tuple[float, float]]:
        """Corners of the shortest walk from ``a`` to ``b`` (without ``a``, ending at ``b``)."""
        sa, sb = self._snap(a), self._snap(b)
        corners = [(float(x), float(y)) for x, y in self.router.compute_waypoints(sa, sb)][1:]
        if not corners or math.hypot(corners[-1][0] - b[0], corners[-1][1] - b[1]) > 1e-9:
            corners.append(b)
        if math.hypot(sa[0] - a[0], sa[1] - a[1]) > 1e-9:
            corners.insert(0, sa)
        out: list[tuple[float, float]] = []
        prev = a
        for c in corners:
            q = c if self._sim_area.is_routable(c) else self._pull_in(prev, c)
            if q is not None:
                out.append(q)
                prev = q
        if not out:
            raise RuntimeError("no routable corner on the path")
        return out

    def _pull_in(
        self, prev: tuple[float, float], c: tuple[float, float]
    ) -> tuple[float, float] | None:
        """A point near corner ``c``, towards ``prev``, that JuPedSim accepts as a target."""
        for f in (0.05, 0.1, 0.2, 0.35, 0.5):
            q = (c[0] + f * (prev[0] - c[0]), c[1] + f * (prev[1] - c[1]))
            if self._sim_area.is_routable(q):
                return q
        return None

    def _snap(self, q: tuple[float, float]) -> tuple[float, float]:
        if shapely.contains_xy(self._route_poly, q[0], q[1]):
            return q
        near = shapely.ops.nearest_points(self._route_poly.buffer(-0.01), shapely.Point(q))[0]
        return (float(near.x), float(near.y))

    # ----------------------------------------------------------------- routine decisions
    def _plan_day(self, people: int, duration: float, rng: np.random.Generator) -> list[_Meeting]:
        r = self.routine
        lay = self.layout
        n = int(rng.poisson(r.meetings_per_hour * duration / 3600.0)) if people >= 2 else 0
        out: list[_Meeting] = []
        for _ in range(n):
            length = float(rng.uniform(r.meeting_min_s, r.meeting_max_s))
            length = min(length, 0.5 * duration)
            t0 = float(rng.uniform(0.1 * duration, max(0.1 * duration, 0.9 * duration - length)))
            room = int(lay.meeting_rooms[int(rng.integers(len(lay.meeting_rooms)))])
            seats = lay.meeting_seats.get(room, [])
            size = int(rng.integers(r.meeting_size_min, r.meeting_size_max + 1))
            size = min(size, people, len(seats))
            if size < 2:
                continue
            who = np.sort(rng.choice(people, size=size, replace=False))
            out.append(
                _Meeting(t0, t0 + length, room, {int(p): seats[k] for k, p in enumerate(who)})
            )
        out.sort(key=lambda m: (m.t0, m.room))
        return out

    def _next_meeting(self, p: _Person, now: float) -> _Meeting | None:
        for m in p.meetings:
            if m.t1 > now + 60.0:
                return m
        return None

    def _choose_next(self, p: _Person, now: float) -> tuple[int, str]:
        r = self.routine
        lay = self.layout
        m = self._next_meeting(p, now)
        if m is not None and m.t0 - r.meeting_lead_s <= now:
            p.meetings.remove(m)
            p.meeting = m
            return m.seats[p.idx], "meeting"
        if now >= p.leave:
            return lay.entrance, "exit"
        if p.purpose != "desk" and (p.purpose != "visit" or p.rng.random() >= r.chain_visit_prob):
            return p.desk, "desk"
        if p.rng.random() < r.colleague_visit_prob and len(lay.desks) > 1:
            other = int(p.rng.integers(len(lay.desks) - 1))
            other += other >= p.idx
            room = lay.place_room[lay.desks[other]]
        else:
            rooms = sorted(lay.visit_points)
            room = rooms[int(p.rng.integers(len(rooms)))]
        pts = [q for q in lay.visit_points.get(room, []) if q != p.place]
        if not pts:
            return p.desk, "desk"
        return pts[int(p.rng.integers(len(pts)))], "visit"

    def _dwell_end(self, p: _Person, now: float, duration: float) -> float:
        r = self.routine
        if p.purpose == "meeting" and p.meeting is not None:
            end = max(p.meeting.t1, now + 30.0) + float(p.rng.uniform(0.0, 60.0))
            p.meeting = None
            return min(end, max(p.leave, now + 5.0))
        if p.purpose == "desk":
            mean = min(r.desk_dwell_mean_s, duration / 4.0)
            sigma = 0.6
            d = float(p.rng.lognormal(math.log(mean) - 0.5 * sigma * sigma, sigma))
            d = max(d, min(r.desk_dwell_min_s, mean / 4.0))
        else:
            d = float(p.rng.uniform(r.visit_dwell_min_s, r.visit_dwell_max_s))
            d = min(d, max(duration / 8.0, 10.0))
        end = now + d
        m = self._next_meeting(p, now)
        if m is not None:
            end = min(end, m.t0 - r.meeting_lead_s)
        end = min(end, p.leave if now < p.leave else now + 5.0)
        return max(end, now + 5.0)

    # ----------------------------------------------------------------- simulation
    def run_day(
        self,
        people: int,
        duration: float,
        rng_day: np.random.Generator,
        person_rngs: list[np.random.Generator],
        speeds: list[float],
    ) -> tuple[list[Track], list[set[int]], DayStats]:
        """Simulate one day of ``duration`` seconds; times are seconds from the day's start."""
        r = self.routine
        lay = self.layout
        sim = self.sim
        stats = DayStats()
        meetings = self._plan_day(people, duration, rng_day)
        spread = min(r.arrival_spread_s, 0.1 * duration)
        persons: list[_Person] = []
        self._events = []
        self._seq = 0
        events = self._events
        for i in range(people):
            prng = person_rngs[i]
            arrive = float(prng.uniform(0.0, spread))
            leave = duration - float(prng.uniform(0.5 * spread, spread)) - 60.0
            p = _Person(i, prng, speeds[i], lay.desks[i], arrive, max(leave, arrive + 1.0))
            p.meetings = [m for m in meetings if i in m.seats]
            p.place = lay.entrance
            p.dwell_start = arrive
            persons.append(p)
            self._push(arrive, i)
        walking: dict[int, int] = {}
        step_s = r.dt * r.record_steps
        now = 0.0
        hard_end = duration + 1800.0
        while True:
            if walking:
                try:
                    sim.iterate(r.record_steps)
                except RuntimeError as exc:
                    # an agent was pushed out of the walkable area: take it out, put it back inside
                    self._recover(persons, walking, stats, str(exc))
                    continue
                now += step_s
                stats.walking_s += step_s
                present: set[int] = set()
                for a in sim.agents():
                    aid = a.id
                    present.add(aid)
                    p = persons[walking[aid]]
                    x, y = a.position
                    p.vertex(now, (x, y), False)
                    tx, ty = p.route[p.leg]
                    if math.hypot(tx - x, ty - y) <= (
                        r.arrive_m if p.leg == len(p.route) - 1 else r.corner_m
                    ):
                        if p.leg == len(p.route) - 1:
                            p.arrived = True
                            sim.mark_agent_for_removal(aid)
                            continue
                        p.leg += 1
                        a.target = p.route[p.leg]
                    if now - p.walk_started > r.max_walk_s or now > hard_end:
                        sim.mark_agent_for_removal(aid)
                    elif now - p.prog_t >= r.stall_s:
                        # deadlock (two bodies in a narrow gap): step out, wait, step back in
                        if math.hypot(x - p.prog_xy[0], y - p.prog_xy[1]) < r.stall_m:
                            if p.resumes < r.max_resumes:  # else: moved on without walking
                                p.pausing = True
                            sim.mark_agent_for_removal(aid)
                        p.prog_t, p.prog_xy = now, (x, y)
                for aid in [a for a in walking if a not in present]:
                    p = persons[walking.pop(aid)]
                    if p.pausing:
                        p.pausing = False
                        p.resumes += 1
                        stats.stalls += 1
                        p.resume_xy = p.resume_at or (p.x[-1], p.y[-1])
                        p.resume_at = None
                        self._push(now + float(p.rng.uniform(1.0, 4.0)), p.idx)
                    else:
                        self._arrive(p, now, duration, stats)
                        p.arrived = False
            elif events:
                now = max(now, events[0][0])
            else:
                break
            while events and events[0][0] <= now + 1e-9:
                _, _, i = heapq.heappop(events)
                p = persons[i]
                aid = self._depart(p, now, duration, stats)
                if aid is None:
                    self._push(now + 1.0, i)
                elif aid >= 0:
                    walking[aid] = i
        tracks = [p.track() for p in persons]
        return tracks, [p.rooms_visited for p in persons], stats

    def _depart(self, p: _Person, now: float, duration: float, stats: DayStats) -> int | None:
        """Put person ``p`` into the simulation towards their next place.

        Returns the agent id, ``None`` to retry a second later (start blocked by another
        body), or -1 when the person was moved without walking (blocked for too long).
        """
        lay = self.layout
        resuming = p.resume_xy is not None
        if resuming:
            dest, purpose = p.dest, p.dest_purpose
        elif p.purpose == "out":
            dest, purpose = p.desk, "desk"
        else:
            if p.dest < 0:
                p.dest, p.dest_purpose = self._choose_next(p, now)
            dest, purpose = p.dest, p.dest_purpose
            if dest == p.place:  # nothing to walk: stay a little longer
                p.dest = -1
                return None
        start = p.resume_xy if p.resume_xy is not None else lay.places[p.place]
        params = _agent_parameters(
            self.routine.model,
            position=start,
            journey_id=self.journey,
            stage_id=self.stage,
            desired_speed=p.speed,
            radius=self.routine.radius_m,
        )
        try:
            route = self.path(start, lay.places[dest])
            aid = int(self.sim.add_agent(params))
            p.route, p.leg = route, 0
            self.sim.agent(aid).target = route[0]
        except RuntimeError:
            stats.retries += 1
            p.tries += 1
            if p.tries < (30 if resuming else 300):
                return None
            aid = -1  # never got in: move the person without walking
        p.tries = 0
        p.prog_t, p.prog_xy = now, start
        if resuming:
            p.resume_xy = None
            if aid >= 0:
                return aid
            stats.stuck += 1
            p.ends.append(p.t[-1])
        else:
            if p.purpose != "out" and now > p.dwell_start:
                p.starts.append(p.dwell_start)
                p.vertex(p.dwell_start, start, p.dwell_seated)
                p.vertex(now, start, p.dwell_seated)
                p.ends.append(now)
            p.dest, p.dest_purpose = dest, purpose
            p.walk_started = now
            p.resumes = 0
            stats.trips += 1
            if aid >= 0:
                p.starts.append(now)
                p.vertex(now, start, False)
                return aid
            stats.stuck += 1
        end = self._settle(p, now + TELEPORT_GAP_S, duration)
        if end is not None:
            self._push(end, p.idx)
        return -1

    def _recover(
        self, persons: list[_Person], walking: dict[int, int], stats: DayStats, message: str
    ) -> None:
        """Pause the agents JuPedSim moved (or would move) out of the walkable polygon.

        Each is resumed a few seconds later at the nearest point well inside the polygon.
        """
        found = re.search(r"Point \(([-0-9.e+]+), ([-0-9.e+]+)\)", message)
        bad = (float(found.group(1)), float(found.group(2))) if found else None
        culprits: set[int] = set()
        best, best_d = -1, math.inf
        for a in self.sim.agents():
            x, y = a.position
            if not shapely.contains_xy(self._inside, x, y):
                culprits.add(a.id)
            if bad is not None:
                d = math.hypot(x - bad[0], y - bad[1])
                if d < best_d:
                    best, best_d = a.id, d
        if best >= 0 and best_d < 1.0:
            culprits.add(best)
        if not culprits:
            raise InputError(f"JuPedSim failed on a step: {message}")
        for aid in sorted(culprits):
            x, y = self.sim.agent(aid).position
            p = persons[walking[aid]]
            q = shapely.ops.nearest_points(self._inner, shapely.Point(x, y))[0]
            self.sim.mark_agent_for_removal(aid)
            if p.resumes < self.routine.max_resumes:
                p.pausing = True
                p.resume_at = (float(q.x), float(q.y))
            # else: removed for good; _arrive() moves the person on without walking
        stats.recoveries += 1

    def _push(self, t: float, person: int) -> None:
        heapq.heappush(self._events, (t, self._seq, person))
        self._seq += 1

    def _arrive(self, p: _Person, now: float, duration: float, stats: DayStats) -> None:
        dest_xy = self.layout.places[p.dest]
        if p.arrived:
            p.vertex(now, dest_xy, False)
            p.ends.append(now)
            at = now
        else:  # removed before reaching the place (stuck): break the track, jump there
            stats.stuck += 1
            p.ends.append(p.t[-1])
            at = now + TELEPORT_GAP_S
        end = self._settle(p, at, duration)
        if end is not None:
            self._push(end, p.idx)

    def _settle(self, p: _Person, at: float, duration: float) -> float | None:
        """Person ``p`` is at its destination from ``at``; returns the dwell end (None: left)."""
        p.place = p.dest
        p.purpose = p.dest_purpose
        p.dest = -1
        p.rooms_visited.add(self.layout.place_room[p.place])
        if p.purpose == "exit":
            p.purpose = "out-done"
            return None
        p.dwell_start = at
        p.dwell_seated = p.purpose in ("desk", "meeting")
        return self._dwell_end(p, at, duration)
