"""Doorways from the movement itself: where a room's tracks join the rest of the building.

Linked space from a working week is a net of walking lanes, not a filled map: every lane is
narrow, so clearance minima (the paper's critical points) mark lanes, not doors. What a
map-based segmenter cannot see is how the lanes are organised. All tracks into a room with one
door pass through that door, so in the skeleton graph of linked space the room's lanes hang off
the rest by a single path — a *bridge* of the graph. A bridge is a doorway when the part it cuts
off is room-like:

* it spans at least ``min_extent`` metres (a desk's own spur does not),
* optionally, people stay there: it holds at least ``min_dwell_share`` of the sightings its
  lanes would hold if used like the building's average lane (default 0: on cleaned sightings,
  where every seldom-walked lane is kept, the dwell test only rejected real rooms),
* and, after removing rooms nested further in, what remains still satisfies both and reaches
  beyond the way through it to those rooms (a lane leading to a room is not a room itself).
  Where it does not, but what remains and the bridge span less than two rooms
  (``2 * min_extent``) — too short for a corridor with doors along it — the rooms further in
  are branches of one room entered here (a door, then the lanes to each group of desks): the
  doorway is this bridge.

Lanes fanning out from a junction inside a room to single places — a desk each, walked
straight from the door — are bridges too, and each spans a room's extent. A room-sized subtree
that is a *single lane* (all of it within ``LANE_REACH_M`` of the way from its entry to its far
end) and has a single-lane sibling at the same junction, below the root, is a lane of the room
that junction lies in, not a room (:class:`_Fans`); the room's doorway is where the lanes enter.
People walk straight across open floor, so lanes that *fork ahead* — a junction reached by one
lane, where this subtree and a sibling both leave within ``FORK_DEG`` of the way in — part for
different places in one space; a room off a way is entered by a branch to the side
(:meth:`_Fans.forks_ahead`).

Each bridge tree is rooted at its centroid by lane length (:func:`_hubs`): walks between rooms
pass through it, so in a building of rooms off a corridor the corridor is the root and the rooms
hang off it on every side. Where another node is nearly as central (its largest part holds at
most ``HUB_SLACK`` more of the lanes), the root is the one of them that finds the most rooms:
in a small building two rooms can hold about equal lanes over a short corridor, and the room
not chosen then loses its corridor door (the corridor's pieces hang under it, no rooms
themselves; the drift scenario's building at site 100). In a small building the busiest room
can hold most lanes and be the root: when every room found lies beyond one lane leaving the
root that is no room itself (a corridor) — or the root is walked like a room (a compact box
densely covered by lanes) and one such lane leaves it, whatever rooms open straight off it —
and both root and that corridor span a room, the root is a room and the bridge to the corridor
its doorway, placed from the room's end. A room walked solid (busy, or small) has a short
skeleton but a large clearance; its size counts the space its lanes span, widened by their
clearance.

A room walked in a single short lane — a small office entered to sit at its desk — spans
less than ``min_extent`` and passes none of these tests. But people sit for hours where they
pass in a second, so a seat stands out of the lane dwell by orders of magnitude
(``SEAT_RATIO``). With *seat_ratio* set, a leaf of the bridge tree off its root (no room
found further in) that holds a seat and spans at least ``SEAT_MIN_M`` is a room however
small; its doorway is marked ``seated``. :func:`treadmap.topology.walked.walked_doors` asks
this of the walked floor, where the lanes through one door are closed into one passage. With
*seat_marks* set, a room off the root found by its size whose lanes hold a seat is marked
``seated`` too: a room someone sits in off a corridor is kept however little of it the lanes
cover (the region decisions merge regions under a room's area into a neighbour).

A room with several doors hangs off the rest by several paths. Two lanes (a 2-edge cut) cut
off more stretches of corridor and loops of lanes inside one room than rooms with two doors,
so they make no doorway; three lanes do, where someone sits beyond them (:func:`triple_doors`,
the 3-edge cuts found by cycle-space labels): people sit in rooms, not in corridors.
Rooms whose doorway lies in a dead spot are separate pieces of seen space; :func:`gap_doors`
joins them where trusted links cross the gap, and a piece no larger than a room is one room
(:func:`outside_room_pieces`): the bridges inside it are its own lanes.

Two regions touching along more than a door's width are one room split at a branching of its
lanes (:func:`merge_wide_openings`). Rooms do not overlap either: two regions joined by a doorway
whose lanes' boxes are both no larger than a room (``OVERLAP_ROOM_M2``) and overlap by
``OVERLAP_SHARE`` of the smaller (and ``OVERLAP_DEPTH_M`` deep) are lanes of one room cut apart
where they fork on the way to different desks, and are one region — when the smaller is a leaf
(no doorway but this one: not a way through) and the group so joined has at most
``OVERLAP_MAX_DOORS`` doorways to the rest (not a hub walked through;
:func:`merge_overlapping_rooms`). Free space for all this is :func:`movement_space`: every
seen cell and every linked edge of the (reflection-free) Linkage Diagram, and the lanes of
rooms seldom entered rejoined across their gaps.

A lane through a door may fork just inside it — to the side, and on into the room — so that
the bridge of the way in and the bridge on beyond the fork both cut off a room. A doorway
nearer than ``NESTED_DOOR_M`` to the doorway of the room around it is that door again, and only
the outer one stays (seeds 1 / 2 of the dev plans: recall +0.013 / +0.008, doorway F1 +0.014 /
+0.008, mean best IoU +0.013 / +0.004; precision −0.001 / −0.002, adjacency F1 0 / −0.003).

The doorway is placed on the bridge path ``door_offset`` (1 m, half a corridor) from the
junction on the corridor side — where a lane leaves the corridor's centre line — or midway when
the path is shorter, with a line across linked space there. Given the walked floor (the lanes
closed over the gaps between them, :func:`treadmap.topology.walked.walked_floor`), it moves to
where that floor is narrowest within ``NARROW_REACH_M`` of the junction, and narrower than at
the junction: the lanes through a door close into a passage between its jambs, narrower than
the corridor's floor before it and the fan of lanes beyond (on the 14 dev plans, seeds 1 / 2:
doorway F1 +0.013 / +0.001, mean best IoU +0.002 / +0.006, recall +0.002 / +0.005; bridge
doorways 0.5–1.5 m too deep in the room fell from 44 to 35 on seed 1). Where the space there
is wider than a door, the doorway lies at the narrowest point of the path. A line that does
not part the way there (it ends on a speck of never-linked cells inside the lane, which the way
goes round) moves along the path, up to ``SHIFT_M``, to one that does.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection, Sequence
from dataclasses import dataclass, replace

import networkx as nx
import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

from treadmap.model import LinkageDiagram
from treadmap.topology.critical import CriticalPoint, _second_obstacle, line_pixels
from treadmap.topology.graph import refine
from treadmap.topology.linked import free_space_estimate, rejoined_lanes
from treadmap.topology.skeleton import Skeleton
from treadmap.topology.space import FOUR, Space, box_extent

#: A single lane (one walk to one place) stays within this of its way: half a door width.
LANE_REACH_M = 0.75
#: Lanes forking ahead: both branches keep within this of the way in (a symmetric three-way
#: split is 60° either side; a branch into a room off a corridor turns about 90°).
FORK_DEG = 60.0
#: A lane's heading at a junction is measured over this length of it.
HEADING_M = 1.0
#: A hub walked like a room (:meth:`_Side.walked_like_a_room`): its lanes' box is at most this
#: much longer than wide (a corridor is many times longer) ...
HUB_ASPECT = 2.0
#: ... and holds at least this much lane per square metre of it (lanes a metre or two apart; a
#: ring of corridors round a block has a compact box but little lane in it).
HUB_LANE_PER_M2 = 0.5
#: A seat: lane dwell (:func:`_lane_dwell`) at least this many times its median along the
#: lanes. Someone sits there for hours where a lane is passed in a second: on the dev weeks
#: seats stand 300–400 times the median and every other place below 70 (40–250 score alike).
SEAT_RATIO = 100.0
#: A room found by its seat spans at least this, metres: its lane crosses the wall from the
#: corridor and reaches the desk (a lane's stub beside the corridor does not).
SEAT_MIN_M = 1.0
#: ... and shows at least this much lane beyond its doorway, m² (the lane to the desk and the
#: seat): a stub beyond the line comes and goes from epoch to epoch.
SEAT_ROOM_M2 = 0.25


@dataclass(slots=True)
class _Side:
    """Lanes of one side of a cut: length and dwell, the box of the space they cover (pixels,
    each lane pixel widened by its clearance), the largest clearance (metres) and the largest
    lane dwell (a seat, :data:`SEAT_RATIO`)."""

    length: float = 0.0
    dwell: float = 0.0
    jmin: float = float(1 << 30)
    jmax: float = -1.0
    imin: float = float(1 << 30)
    imax: float = -1.0
    reach: float = 0.0
    peak: float = 0.0

    def add(self, o: _Side) -> None:
        self.length += o.length
        self.dwell += o.dwell
        self.jmin = min(self.jmin, o.jmin)
        self.jmax = max(self.jmax, o.jmax)
        self.imin = min(self.imin, o.imin)
        self.imax = max(self.imax, o.imax)
        self.reach = max(self.reach, o.reach)
        self.peak = max(self.peak, o.peak)

    def extent(self, res: float) -> float:
        if self.jmax < 0:
            return 0.0
        return float(np.hypot(self.jmax - self.jmin, self.imax - self.imin) * res)

    def room_sized(self, res: float, min_extent: float) -> bool:
        """Whether the side spans a room: its space is *min_extent* across, and it has that
        much lane or is that wide at some point (a busy room is walked solid, so its skeleton
        is short but its clearance large)."""
        return self.extent(res) >= min_extent and (
            self.length >= min_extent or 2.0 * self.reach >= min_extent)

    def walked_like_a_room(self, res: float) -> bool:
        """Whether the lanes cover a room-shaped box densely: at most ``HUB_ASPECT`` times
        longer than wide, with ``HUB_LANE_PER_M2`` of lane per m² of it (the hub of a bridge
        tree that is a room, not a corridor)."""
        if self.jmax < 0:
            return False
        h, w = (self.jmax - self.jmin) * res, (self.imax - self.imin) * res
        return (max(h, w) <= HUB_ASPECT * max(min(h, w), 1e-9)
                and self.length >= HUB_LANE_PER_M2 * h * w)


def _edge_side(pix: npt.NDArray[np.int64], nx_: int, res: float,
               dwell: npt.NDArray[np.float64], length: float,
               clearance: npt.NDArray[np.float64]) -> _Side:
    js, is_ = np.divmod(pix, nx_)
    c = clearance[pix]
    r = c / res
    return _Side(length=length, dwell=float(dwell[pix].sum()), jmin=float((js - r).min()),
                 jmax=float((js + r).max()), imin=float((is_ - r).min()),
                 imax=float((is_ + r).max()), reach=float(c.max()),
                 peak=float(dwell[pix].max()))


def _lane_dwell(space: Space) -> npt.NDArray[np.float64]:
    """Sightings near each pixel (flat): dwell spread over a 0.6 m box so lanes collect it."""
    assert space.dwell is not None
    size = 2 * max(1, int(round(0.6 / space.res))) + 1
    return np.asarray(ndi.uniform_filter(space.dwell, size=size), dtype=np.float64).ravel()


def bridge_doors(
    g: nx.MultiGraph, skel: Skeleton, space: Space, *, min_extent: float = 2.0,
    min_dwell_share: float = 0.0, door_offset: float | None = 1.0,
    max_width: float | None = None, leaves_only: bool = False,
    rooms_at: Sequence[tuple[int, int]] = (), seat_ratio: float | None = None,
    seat_marks: float | None = None,
    floor_clearance: npt.NDArray[np.float64] | None = None,
) -> list[CriticalPoint]:
    """Doorway lines on the bridges of the skeleton graph that cut off room-like parts.

    Parameters
    ----------
    g : networkx.MultiGraph
        The skeleton graph of linked space (Fig. 9), before pruning.
    skel : Skeleton
    space : Space
        Linked space with its dwell layer (without it, no doorways).
    min_extent : float, keyword-only
        The smallest span of a room, metres (module docstring).
    min_dwell_share : float, keyword-only
        Optional dwell test (module docstring); 0 disables it.
    door_offset : float or None, keyword-only
        Distance of the doorway line from the bridge's corridor-side end, metres; None: the
        middle of the bridge.
    max_width : float or None, keyword-only
        A door's width: where the space at the offset is wider, the narrowest point of the
        bridge is taken instead (:func:`_door_on`).
    leaves_only : bool, keyword-only
        Only rooms with no room found further in (and no hub taken for a room): the doorways
        a coarser view of the lanes adds to those of the lanes themselves.
    rooms_at : sequence of (int, int), keyword-only
        With *leaves_only*, pixels of doorways found otherwise: a part whose lanes (or the
        bridge into it) pass nearest to one holds a room already and is no leaf.
    seat_ratio : float or None, keyword-only
        Where set, a leaf off the root holding a seat (lane dwell at least *seat_ratio* times
        its median along the lanes) and spanning ``SEAT_MIN_M`` is a room however small
        (module docstring); its doorway is marked ``seated``.
    seat_marks : float or None, keyword-only
        Where set, the doorway of a room off the root found by its size (not by a seat) is
        marked ``seated`` when its lanes and the bridge into it hold lane dwell at least
        *seat_marks* times the median along the lanes: a room someone sits in, kept however
        small its region (module docstring). Its doorway lies where it would anyway; as a
        seated one it also stays on inferred floor (:func:`seen_narrowings`) and, on the
        walked floor, across a corridor (:func:`treadmap.topology.walked.walked_doors`).
    floor_clearance : float array or None, keyword-only
        The clearance (:func:`~treadmap.topology.skeleton.clearance_field`, metres) of the
        walked floor of *space* (:func:`treadmap.topology.walked.walked_floor`, same raster).
        Where given, a doorway moves to where the walked floor is narrowest near the
        bridge's corridor-side end (:func:`_door_on`).

    Returns
    -------
    list of CriticalPoint
        One doorway line per room found, sorted by pixel.

    Examples
    --------
    Three rooms hanging off one corridor lane by a spur each give three doorways, one per
    spur, and none in the corridor between them (its centroid is the root of the bridge tree):

    >>> import numpy as np
    >>> from treadmap.topology.space import Space
    >>> from treadmap.topology.skeleton import skeleton_of
    >>> from treadmap.topology.graph import skeleton_graph
    >>> free = np.zeros((50, 170), dtype=bool)
    >>> free[8:10, 27:149] = True
    >>> for c in (20, 75, 130):
    ...     free[9:22, c + 12:c + 14] = True
    ...     for k in range(0, 25, 6):
    ...         free[22 + k:24 + k, c:c + 26] = True
    ...     for k in range(0, 27, 6):
    ...         free[22:46, c + k:c + k + 2] = True
    >>> space = Space(free=free, res=0.15, dwell=free.astype(float))
    >>> skel = skeleton_of(space)
    >>> doors = bridge_doors(skeleton_graph(skel, space.res), skel, space, max_width=1.5)
    >>> sorted(int(c.p[1]) for c in doors)
    [32, 87, 142]

    A lane 1.2 m long off a corridor spans no room, unless someone sits at its end:

    >>> free = np.zeros((30, 120), dtype=bool)
    >>> free[5:7, 5:115] = True                 # the corridor lane, 16.5 m
    >>> free[7:15, 60:62] = True                # a short lane into an office
    >>> dwell = free.astype(float)
    >>> skel = skeleton_of(Space(free=free, res=0.15, dwell=dwell))
    >>> g = skeleton_graph(skel, 0.15)
    >>> bridge_doors(g, skel, Space(free=free, res=0.15, dwell=dwell), max_width=1.5,
    ...              seat_ratio=100.0)
    []
    >>> dwell[13:15, 60:62] = 5000.0            # a desk: hours of sightings
    >>> [(c.p, c.seated) for c in bridge_doors(
    ...     g, skel, Space(free=free, res=0.15, dwell=dwell), max_width=1.5, seat_ratio=100.0)]
    [((10, 60), True)]
    """
    if g.number_of_edges() == 0 or space.dwell is None:
        return []
    ny, nx_ = space.shape
    res = space.res
    dw = _lane_dwell(space)
    solid = _without_specks(space)
    narrow = None if floor_clearance is None else floor_clearance.ravel()
    cl = skel.clearance.ravel()
    simple = nx.Graph()
    multi: set[tuple[int, int]] = set()
    for u, v, d in g.edges(data=True):
        key = (min(u, v), max(u, v))
        if u == v:
            continue
        if simple.has_edge(u, v):
            multi.add(key)
            continue
        simple.add_edge(u, v, pixels=d["pixels"], length=d["length"])
    simple.add_nodes_from(g.nodes)
    bridges = [(min(u, v), max(u, v)) for u, v in nx.bridges(simple)]
    bridges = [b for b in bridges if b not in multi]
    if not bridges:
        return []
    bset = set(bridges)
    # 2-edge-connected components and their statistics
    rest = simple.copy()
    rest.remove_edges_from(bridges)
    comp_of: dict[int, int] = {}
    comps = sorted((sorted(c) for c in nx.connected_components(rest)), key=lambda c: c[0])
    stats: list[_Side] = []
    for k, c in enumerate(comps):
        for n in c:
            comp_of[n] = k
        stats.append(_Side())
    for u, v, d in simple.edges(data=True):
        if (min(u, v), max(u, v)) in bset:
            continue
        stats[comp_of[u]].add(_edge_side(d["pixels"], nx_, res, dw, d["length"], cl))
    for u, v, d in g.edges(data=True):
        if u == v:
            stats[comp_of[u]].add(_edge_side(d["pixels"], nx_, res, dw, d["length"], cl))
    tree = nx.Graph()
    tree.add_nodes_from(range(len(comps)))
    for u, v in bridges:
        tree.add_edge(comp_of[u], comp_of[v], bridge=(u, v), length=simple.edges[u, v]["length"])
    held, held_bridges = _holding(simple, comp_of, bset, rooms_at if leaves_only else (), nx_)
    total_len = sum(s.length for s in stats) + sum(
        simple.edges[b]["length"] for b in bridges)
    lanes = np.unique(np.concatenate([d["pixels"] for _, _, d in simple.edges(data=True)]))
    dwell_per_m = float(dw[lanes].sum()) / max(total_len, 1e-9)
    median_dwell = float(np.median(dw[lanes]))
    seat = float("inf") if seat_ratio is None else seat_ratio * median_dwell
    marks = float("inf") if seat_marks is None else seat_marks * median_dwell

    def with_bridge(side: _Side, br: tuple[int, int]) -> _Side:
        # *side* and the lane of bridge *br*
        both = _Side()
        both.add(side)
        e = simple.edges[br]
        both.add(_edge_side(e["pixels"], nx_, res, dw, e["length"], cl))
        return both

    def door_from(br: tuple[int, int], comp: int,
                  offset: float | None = door_offset) -> CriticalPoint | None:
        # the doorway on bridge *br*, its path read from its end in component *comp*
        pix = simple.edges[br]["pixels"]
        start = br[0] if comp_of[br[0]] == comp else br[1]
        if int(pix[-1]) == start:
            pix = pix[::-1]
        return _door_on(pix, skel, space, offset=offset, max_width=max_width, solid=solid,
                        narrow=narrow)

    def from_root(root: int) -> list[CriticalPoint]:
        # the doorways of one bridge tree rooted at *root*
        out: list[CriticalPoint | None] = []
        order = list(nx.dfs_postorder_nodes(tree, source=root))
        parent = {root: -1}
        for a, b in nx.dfs_edges(tree, source=root):
            parent[b] = a
        # lanes (statistics and graph nodes) of each subtree not yet given to a room nested
        # further in, and the graph nodes where the doorways of those rooms leave it
        fans = _Fans(tree, parent, comps, comp_of, simple, stats, space, dw, cl,
                     min_extent=min_extent)
        unclaimed: dict[int, _Side] = {}
        nodes_of: dict[int, set[int]] = {}
        ports_of: dict[int, list[int]] = {}
        cuts_in: dict[int, list[int]] = {}  # indices into *out* of the doorways in a subtree
        holds: dict[int, bool] = {}  # a doorway found otherwise lies in the subtree
        for node in order:
            s = _Side()
            s.add(stats[node])
            own = set(comps[node])
            ports: list[int] = []
            for ch in sorted(tree.neighbors(node)):
                if parent.get(ch) == node:
                    br = tree.edges[node, ch]["bridge"]
                    e = simple.edges[br]
                    s.add(_edge_side(e["pixels"], nx_, res, dw, e["length"], cl))
                    s.add(unclaimed[ch])
                    own |= nodes_of[ch]
                    ports += ports_of[ch]
                    if not nodes_of[ch]:  # the child is a room: its doorway leaves from here
                        ports.append(br[0] if comp_of[br[0]] == node else br[1])
            unclaimed[node], nodes_of[node], ports_of[node] = s, own, ports
            holds[node] = node in held or any(
                holds[ch] or _key(tree.edges[node, ch]["bridge"]) in held_bridges
                for ch in tree.neighbors(node) if parent.get(ch) == node)
            if node == root:
                continue
            br = tree.edges[parent[node], node]["bridge"]
            inner = br[0] if comp_of[br[0]] == node else br[1]
            room_like = (s.room_sized(res, min_extent)
                         and s.dwell >= min_dwell_share * dwell_per_m * s.length)
            if room_like and parent[node] != root:
                # lanes fanning out from a junction inside a room to single places (desks)
                # are lanes of that room: a lone lane is no room when a sibling is one too
                room_like = not fans.of_one_room(node)
            if room_like and parent[node] != root:
                # people walk straight across open floor: where lanes fork ahead of the way in,
                # they part for different places in one room; a door is off to the side
                room_like = not fans.forks_ahead(node)
            if room_like and ports:
                # lanes that only lead on to rooms further in are a corridor, not a room:
                # a room reaches beyond the way through it (as in :func:`triple_doors`)
                room_like = _reach_beyond_way(simple, own, [inner, *ports], nx_) * res \
                    >= min_extent / 2
            nested = [k for ch in sorted(tree.neighbors(node)) if parent.get(ch) == node
                      for k in cuts_in.get(ch, [])]
            cuts_in[node] = nested
            # the lanes from this bridge's door to the rooms found further in: when they span
            # less than two rooms side by side — too short for a corridor with doors along it —
            # those rooms are branches of one room entered here (a door, then the lanes to each
            # group of desks)
            if (not room_like and nested
                    and with_bridge(s, br).extent(res) < 2.0 * min_extent and fans.room(node)):
                for k in nested:
                    out[k] = None
                room_like = True
            seated = False
            if not (room_like or ports or nested) and parent[node] == root:
                # a short lane into a room where someone sits: a room however small
                lane = with_bridge(s, br)
                seated = room_like = lane.peak >= seat and lane.extent(res) >= SEAT_MIN_M
            if room_like and leaves_only and (ports or nested or holds[node]
                                              or _key(br) in held_bridges):
                room_like = False
            if room_like:
                # a seated room's lane is short: its door midway, the seat beyond it
                cp = door_from(br, parent[node], None if seated else door_offset)
                if cp is not None:
                    # a room off the corridor someone sits in; deeper in, a seat is a desk of
                    # the room the lanes are in (marking those split rooms: recall -0.013)
                    cp.seated = seated or (seat_marks is not None and parent[node] == root
                                           and with_bridge(s, br).peak >= marks)
                    # a room's doorway just inside this one is this door again
                    for k in nested:
                        o = out[k]
                        if o is not None and np.hypot(o.p[0] - cp.p[0], o.p[1] - cp.p[1]) \
                                * res < NESTED_DOOR_M:
                            out[k] = None
                    out.append(cp)
                    cuts_in[node] = [len(out) - 1]
                    unclaimed[node], nodes_of[node], ports_of[node] = _Side(), set(), []
        # the hub is the room, not the corridor, when every room found lies beyond one lane
        # leaving it that is no room itself (a corridor): in a small building the best walked
        # room can hold most lanes. Then the bridge to that corridor is the hub's doorway. So
        # it is when the hub is walked like a room (compact, dense) and one such lane leaves
        # it, whatever rooms open straight off it.
        kids = [ch for ch in sorted(tree.neighbors(root)) if parent.get(ch) == root]
        beyond = [ch for ch in kids if any(out[k] is not None for k in cuts_in.get(ch, []))]
        ways = [ch for ch in beyond if nodes_of[ch]]
        if not leaves_only and len(ways) == 1 and (
                len(beyond) == 1 or stats[root].walked_like_a_room(res)):
            corridor = ways[0]
            hub = _Side()
            hub.add(stats[root])
            for ch in kids:
                if ch != corridor and nodes_of[ch]:
                    hub.add(unclaimed[ch])
            br = tree.edges[root, corridor]["bridge"]
            way = with_bridge(unclaimed[corridor], br)
            if hub.room_sized(res, min_extent) and way.room_sized(res, min_extent):
                # the lane may be the corridor itself: the door is where it enters the room
                cp = door_from(br, root)
                if cp is not None:
                    out.append(cp)
        return [c for c in out if c is not None]

    found: list[CriticalPoint] = []
    lane_length = [s.length for s in stats]
    for root_set in nx.connected_components(tree):
        # of the near-centroids (:func:`_hubs`), the root that explains the most rooms: in a
        # small building two rooms can hold about equal lanes, and the corridor then hangs
        # under the one not chosen
        best: list[CriticalPoint] = []
        for k, root in enumerate(_hubs(tree, sorted(root_set), lane_length)):
            doors = from_root(root)
            if k == 0 or len(doors) > len(best):
                best = doors
        found += best
    found.sort(key=lambda c: c.p)
    return found


def _key(e: tuple[int, int]) -> tuple[int, int]:
    return (min(e), max(e))


def _holding(simple: nx.Graph, comp_of: dict[int, int], bridges: set[tuple[int, int]],
             points: Sequence[tuple[int, int]], nx_: int,
             ) -> tuple[set[int], set[tuple[int, int]]]:
    """The 2-edge-connected components and the bridges of *simple* whose lanes pass nearest
    to each of *points* (pixels ``(j, i)``)."""
    if not points:
        return set(), set()
    keys = [_key(e) for e in simple.edges()]
    pix = [np.asarray(simple.edges[k]["pixels"]) for k in keys]
    owner = np.repeat(np.arange(len(keys)), [len(q) for q in pix])
    js, is_ = np.divmod(np.concatenate(pix), nx_)
    _, near = cKDTree(np.column_stack([js, is_])).query(np.asarray(points, dtype=np.float64))
    comps: set[int] = set()
    held: set[tuple[int, int]] = set()
    for k in np.atleast_1d(near).tolist():
        e = keys[int(owner[k])]
        if e in bridges:
            held.add(e)
        else:
            comps.add(comp_of[e[0]])
    return comps, held


class _Fans:
    """Tests on bridge subtrees for :func:`bridge_doors`: single lanes fanning out from one
    junction (desk lanes) and lanes forking ahead of the way in are lanes of one room, not
    rooms; and whether a whole subtree, rooms nested in it included, is room-sized.

    A subtree is a *single lane* when all its lanes stay within ``LANE_REACH_M`` of the way
    from its entry to its far end (:func:`_reach_beyond_way`); the tests are computed lazily
    and cached, since only room-sized subtrees inside a room are asked about."""

    def __init__(self, tree: nx.Graph, parent: dict[int, int], comps: list[list[int]],
                 comp_of: dict[int, int], simple: nx.Graph, stats: list[_Side], space: Space,
                 dwell: npt.NDArray[np.float64], clearance: npt.NDArray[np.float64], *,
                 min_extent: float) -> None:
        self.tree, self.parent, self.comps, self.comp_of = tree, parent, comps, comp_of
        self.simple, self.stats, self.space = simple, stats, space
        self.dwell, self.clearance, self.min_extent = dwell, clearance, min_extent
        self._lane: dict[int, bool] = {}

    def _children(self, n: int) -> list[int]:
        return sorted(c for c in self.tree.neighbors(n) if self.parent.get(c) == n)

    def _subtree(self, n: int) -> tuple[set[int], _Side]:
        """Graph nodes and lane statistics of tree node *n*'s subtree with its bridge."""
        nx_, res = self.space.shape[1], self.space.res
        nodes: set[int] = set()
        side = _Side()
        stack = [n]
        while stack:
            k = stack.pop()
            nodes |= set(self.comps[k])
            side.add(self.stats[k])
            for c in self._children(k):
                e = self.simple.edges[self.tree.edges[k, c]["bridge"]]
                side.add(_edge_side(e["pixels"], nx_, res, self.dwell, e["length"],
                                    self.clearance))
                stack.append(c)
        e = self.simple.edges[self.tree.edges[self.parent[n], n]["bridge"]]
        side.add(_edge_side(e["pixels"], nx_, res, self.dwell, e["length"], self.clearance))
        return nodes, side

    def single_lane(self, n: int) -> bool:
        """Whether tree node *n*'s subtree is a room-sized single lane."""
        if n not in self._lane:
            nodes, side = self._subtree(n)
            lane = side.room_sized(self.space.res, self.min_extent)
            if lane:
                br = self.tree.edges[self.parent[n], n]["bridge"]
                entry = br[0] if self.comp_of[br[0]] == n else br[1]
                dist = nx.single_source_dijkstra_path_length(self.simple.subgraph(nodes), entry,
                                                             weight="length")
                far = max(sorted(dist), key=dist.__getitem__)
                lane = _reach_beyond_way(self.simple, nodes, [entry, far],
                                         self.space.shape[1]) * self.space.res < LANE_REACH_M
            self._lane[n] = lane
        return self._lane[n]

    def room(self, n: int) -> bool:
        """Whether tree node *n*'s whole subtree (nested rooms included) is room-sized and,
        below the root's children, not a desk lane of a room above it (:meth:`of_one_room`)."""
        _nodes, side = self._subtree(n)
        if not side.room_sized(self.space.res, self.min_extent):
            return False
        return self.parent[self.parent[n]] == -1 or not self.of_one_room(n)

    def _heading(self, br: tuple[int, int], at: int) -> npt.NDArray[np.float64]:
        """Direction (pixels) of bridge *br* leaving graph node *at*, over ``HEADING_M``."""
        pix = np.asarray(self.simple.edges[br]["pixels"])
        if int(pix[-1]) == at:
            pix = pix[::-1]
        k = min(len(pix) - 1, max(1, int(round(HEADING_M / self.space.res))))
        nx_ = self.space.shape[1]
        return np.subtract(divmod(int(pix[k]), nx_), divmod(int(pix[0]), nx_)).astype(np.float64)

    def forks_ahead(self, n: int) -> bool:
        """Whether *n* and a sibling both leave their junction within ``FORK_DEG`` of the
        heading of the lane that comes into it (a fork of lanes, not a branch to the side).

        Asked only where the junction is a single graph node reached by a bridge from the
        root's side; a junction inside a mesh of lanes has no one way in."""
        p = self.parent[n]
        if self.parent.get(p, -1) < 0 or len(self.comps[p]) != 1:
            return False
        at = self.comps[p][0]
        way_in = -self._heading(self.tree.edges[self.parent[p], p]["bridge"], at)

        def ahead(c: int) -> bool:
            out = self._heading(self.tree.edges[p, c]["bridge"], at)
            norm = float(np.hypot(*way_in) * np.hypot(*out))
            if norm == 0.0:
                return False
            cos = float(np.dot(way_in, out)) / norm
            return bool(cos > np.cos(np.radians(FORK_DEG)))

        return ahead(n) and any(ahead(c) for c in self._children(p) if c != n)

    def of_one_room(self, n: int) -> bool:
        """Whether *n* is a single lane with a sibling single lane: both fan out in one room."""
        if not self.single_lane(n):
            return False
        return any(self.single_lane(c) for c in self._children(self.parent[n]) if c != n)


#: A node of a bridge tree whose largest part holds at most this share of the lanes more than
#: the centroid's is a near-centroid, a candidate root (:func:`_hubs`). The drift scenario's
#: rooms differ by 0.012 of the lanes; on the 14 dev plans 0.02, 0.05 and 0.1 are within 0.004
#: of the centroid alone on every figure.
HUB_SLACK = 0.05


def _hubs(tree: nx.Graph, nodes: list[int], weight: list[float]) -> list[int]:
    """The centroid of a bridge tree by lane length, then the near-centroids.

    The centroid is the component whose removal leaves no part with more than half of the
    lanes. Walks between rooms pass through it — the corridors — so rooms hang off it on every
    side (ties: the longer lanes, then the lower index). Where two rooms hold about equal lanes
    and the corridor between is short (a small building), a metre of lane decides which is
    the centroid; every node whose largest part exceeds the centroid's by at most
    ``HUB_SLACK`` of all lanes follows, best first.

    Examples
    --------
    Two rooms of about equal lanes, a short corridor under the second:

    >>> import networkx as nx
    >>> tree = nx.Graph()
    >>> tree.add_edge(0, 1, length=1.0)
    >>> tree.add_edge(1, 2, length=1.0)
    >>> _hubs(tree, [0, 1, 2], [47.7, 42.3, 7.4])
    [1, 0]
    >>> _hubs(tree, [0, 1, 2], [30.0, 42.3, 7.4])
    [1]
    """
    if len(nodes) == 1:
        return nodes[:1]
    start = nodes[0]
    order = list(nx.dfs_postorder_nodes(tree, source=start))
    parent = {start: -1}
    for a, b in nx.dfs_edges(tree, source=start):
        parent[b] = a
    below: dict[int, float] = {}
    for n in order:
        below[n] = weight[n] + sum(
            below[c] + tree.edges[n, c]["length"]
            for c in tree.neighbors(n) if parent.get(c) == n)
    total = below[start]

    def largest_part(n: int) -> float:
        parts = [below[c] + tree.edges[n, c]["length"]
                 for c in tree.neighbors(n) if parent.get(c) == n]
        if parent[n] >= 0:
            parts.append(total - below[n])
        return max(parts, default=0.0)

    ranked = sorted(nodes, key=lambda n: (largest_part(n), -weight[n], n))
    cap = largest_part(ranked[0]) + HUB_SLACK * total
    return [n for n in ranked if largest_part(n) <= cap]


#: How far along a bridge path a doorway line may move from its place to one that parts the
#: way (:func:`_door_on`), metres.
SHIFT_M = 0.6
#: A lane from a corridor's centre line reaches the door within this, metres: the corridor's
#: half-width and the wall's thickness, with room to spare (:func:`_door_on`).
NARROW_REACH_M = 1.5
#: A room's doorway nearer than this to the doorway of the room around it (metres) is that
#: door again: the lane through one door forks just inside it, to the side and on into the
#: room, and both bridges of the fork's way in cut off a room (:func:`bridge_doors`; the outer
#: doorway stays). On the 14 dev plans (seeds 1 / 2) 1.0, 1.25, 1.5 and 2.0 m raised recall
#: by 0.011-0.015 / 0.007-0.014 and doorway F1 by 0.010-0.014 / 0.007-0.010; from 1.5 m on,
#: adjacency F1 fell by up to 0.035.
NESTED_DOOR_M = 1.25


def _door_on(pix: npt.NDArray[np.int64], skel: Skeleton, space: Space, *,
             offset: float | None = None, max_width: float | None = None,
             solid: npt.NDArray[np.bool_] | None = None,
             narrow: npt.NDArray[np.float64] | None = None) -> CriticalPoint | None:
    """A doorway line across linked space on a bridge path.

    At *offset* metres from the path's first pixel (its outer end), or the middle when the
    path is shorter or *offset* is None. With *offset* and *narrow* (the walked floor's
    clearance, flattened), the point of the path within :data:`NARROW_REACH_M` of its outer
    end where the walked floor is narrowest is taken instead, when narrower there than both
    at the outer end and at the offset (ties: the one nearest the offset): the lanes through
    a door close into a passage its jambs bound, the corridor's floor before it and the fan
    of lanes into the room beyond are wider. Where the space there is wider than
    *max_width* (a room walked solid right up to its door), the narrowest point of the path
    is taken instead: people squeeze through a door. Where the line there does not part the
    way (its nearest obstacle is a speck of unlinked cells inside the lane, so the way goes
    round it), the nearest point of the path within :data:`SHIFT_M` whose line does is taken; with
    *solid* (:func:`_without_specks`) and no such point, the nearest whose line over the
    specks does (:func:`_line_at`). Failing both, the line at the place found first."""
    nx_ = space.shape[1]
    if len(pix) < 3:
        return None
    js, is_ = np.divmod(pix, nx_)
    steps = np.hypot(np.diff(js), np.diff(is_))
    s = np.concatenate([[0.0], np.cumsum(steps)])
    if offset is not None:
        # the lane from the corridor joins it on the corridor's centre line, about half a
        # corridor (≈ half a door width) from the wall: the door is that far from the outer end
        k = int(np.searchsorted(s, min(offset / space.res, s[-1] / 2.0)))
    else:
        k = int(np.searchsorted(s, s[-1] / 2.0))
    k = min(max(k, 1), len(pix) - 2)
    if narrow is not None and offset is not None:
        near = np.flatnonzero(s <= NARROW_REACH_M / space.res)
        near = near[(near >= 1) & (near <= len(pix) - 2)]
        # narrower than the corridor's floor where the lane leaves it: the door, not the
        # corridor's own floor
        near = near[narrow[pix[near]] < narrow[pix[0]]]
        if len(near) and narrow[pix[near]].min() < narrow[pix[k]]:
            k = _narrowest(near, narrow[pix[near]], s, s[k])
    if max_width is not None:
        c = skel.clearance.ravel()[pix]
        if 2.0 * c[k] > max_width:
            inner = c[1:-1]
            if 2.0 * inner.min() <= max_width:
                # the narrowest point of the way (ties: the one nearest the offset)
                k = _narrowest(np.arange(1, len(pix) - 1), inner, s, s[k])
    first = None
    near = np.flatnonzero(np.abs(s - s[k]) <= SHIFT_M / space.res)
    near = near[(near >= 1) & (near <= len(pix) - 2)]
    order = sorted(near.tolist(), key=lambda q: (abs(s[q] - s[k]), q))
    # lines to the nearest obstacles first; only where none of them parts the way, lines
    # that pass over specks (the blip is then the nearest obstacle all along)
    for mask in (None, solid) if solid is not None else (None,):
        for kk in order:
            cp = _line_at(int(js[kk]), int(is_[kk]), skel, space, mask)
            if cp is None:
                continue
            if first is None:
                first = cp
            if _parts_the_way(space.free, cp, js, is_, kk):
                return cp
    return first


def _narrowest(at: npt.NDArray[np.int64], width: npt.NDArray[np.float64],
               s: npt.NDArray[np.float64], target: float) -> int:
    """The index of *at* (path indices, *width* at each) where *width* is least; of ties,
    the one whose arc length *s* lies nearest *target*."""
    low = at[width <= width.min() + 1e-9]
    return int(low[np.argmin(np.abs(s[low] - target))])


def _line_at(j: int, i: int, skel: Skeleton, space: Space,
             solid: npt.NDArray[np.bool_] | None = None) -> CriticalPoint | None:
    """The critical line through skeleton pixel ``(j, i)``: its nearest obstacle and the
    nearest one on the opposite side; with *solid* (free space with its specks filled,
    :func:`_without_specks`), obstacles of *solid* only, so that a line does not end on a
    blip inside the lane, which the way goes round."""
    q1 = (int(skel.nearest[0, j, i]), int(skel.nearest[1, j, i]))
    mask = space.free
    if solid is not None and solid[q1]:
        mask = solid
        found = _nearest_obstacle(solid, (j, i))
        if found is None:
            return None
        q1 = found
    radius = int(np.ceil(3.0 * np.hypot(q1[0] - j, q1[1] - i))) + 3
    q2 = _second_obstacle(mask, (j, i), q1, radius)
    if q2 is None:
        return None
    width = float(np.hypot(q1[0] - q2[0], q1[1] - q2[1]) * space.res)
    return CriticalPoint(p=(j, i), q1=q1, q2=q2, clearance=float(skel.clearance[j, i]),
                         width=width, prominence=0.0, edge=(-1, -1, -1))


#: Holes of linked space up to this area are specks (cells never linked inside walked floor:
#: positioning blips), not obstacles, for doorway lines (:func:`_line_at`), m².
SPECK_M2 = 0.1


def _without_specks(space: Space) -> npt.NDArray[np.bool_] | None:
    """Free space with its specks (holes up to :data:`SPECK_M2`) filled; None without any."""
    from skimage.morphology import remove_small_holes

    solid = remove_small_holes(space.free, max_size=max(1, int(SPECK_M2 / space.res ** 2)))
    return solid if bool((solid & ~space.free).any()) else None


def _nearest_obstacle(mask: npt.NDArray[np.bool_], p: tuple[int, int],
                      ) -> tuple[int, int] | None:
    """The obstacle pixel of *mask* nearest to *p* (ties: the smallest ``(j, i)``), searched in
    growing windows; None when there is none within the raster."""
    ny, nx_ = mask.shape
    r = 4
    while True:
        ja, jb = max(p[0] - r, 0), min(p[0] + r + 1, ny)
        ia, ib = max(p[1] - r, 0), min(p[1] + r + 1, nx_)
        js, is_ = np.nonzero(~mask[ja:jb, ia:ib])
        if len(js):
            js, is_ = js + ja, is_ + ia
            d2 = (js - p[0]) ** 2 + (is_ - p[1]) ** 2
            k = int(np.lexsort((is_, js, d2))[0])
            # a pixel nearer than the window's edge is the nearest of all
            if d2[k] <= r * r or (ja == 0 and ia == 0 and jb == ny and ib == nx_):
                return int(js[k]), int(is_[k])
        elif ja == 0 and ia == 0 and jb == ny and ib == nx_:
            return None
        r *= 2


def _parts_the_way(free: npt.NDArray[np.bool_], cp: CriticalPoint, js: npt.NDArray[np.int64],
                   is_: npt.NDArray[np.int64], k: int) -> bool:
    """Whether the line of *cp* (at path pixel *k*) parts the path near it: the path's pixels
    just beyond the line on either side fall in different 4-connected pieces of the free
    space round it once the line is cut out (a window a little larger than the line)."""
    rr, cc = line_pixels(cp, free.shape)
    reach = max(abs(q - p) for q, p in zip((*cp.q1, *cp.q2), (*cp.p, *cp.p), strict=True))
    ends = []
    for step in (-1, 1):
        q = k
        # the first path pixel clear of the line (and of its 8-neighbours) on this side
        while 0 < q < len(js) - 1 and (np.abs(rr - js[q]) + np.abs(cc - is_[q]) <= 2).any():
            q += step
        ends.append((int(js[q]), int(is_[q])))
    h = reach + 2 + max(max(abs(a - cp.p[0]), abs(b - cp.p[1])) for a, b in ends)
    lab, (j0, i0) = pieces_round_line(free, cp, h)
    a, b = (int(lab[e[0] - j0, e[1] - i0]) for e in ends)
    return a > 0 and b > 0 and a != b


def pieces_round_line(free: npt.NDArray[np.bool_], cp: CriticalPoint, half: int
                      ) -> tuple[npt.NDArray[np.int32], tuple[int, int]]:
    """The 4-connected pieces of *free* in the window of *half* pixels round the middle of
    *cp*'s line, with the line cut out: their labels (0 off free space) and the window's first
    pixel ``(j0, i0)`` (tests of whether a line parts the way there)."""
    rr, cc = line_pixels(cp, free.shape)
    j0, i0 = max(cp.p[0] - half, 0), max(cp.p[1] - half, 0)
    sub = free[j0:cp.p[0] + half + 1, i0:cp.p[1] + half + 1].copy()
    inside = (rr >= j0) & (rr < j0 + sub.shape[0]) & (cc >= i0) & (cc < i0 + sub.shape[1])
    sub[rr[inside] - j0, cc[inside] - i0] = False
    lab, _ = ndi.label(sub, structure=FOUR)
    return lab, (j0, i0)


def gap_doors(
    space: Space, rooms: npt.NDArray[np.int32], *, max_gap_m: float = 1.2,
    known: set[tuple[int, int]] | None = None,
) -> list[tuple[int, int, CriticalPoint]]:
    """Doorways in dead spots: trusted links joining two separate regions across a short gap.

    Where the positioning system is blind (a dead spot in a doorway), nobody is sighted but
    the links of everyone passing still cross it (paper §4: links "provide data within dead
    spots"). Each region grows into link-only pixels for half of *max_gap_m*; where two
    regions' fronts meet, they are joined by a doorway there: at the contact pixel nearest to
    the middle of all their contact, weighted by traffic (people pass through the whole
    door; the single busiest contact lay beside the door in its wall, 0.5–1.1 m along it, as
    often as in it). Pairs in *known* (already joined by a doorway) are skipped.
    """
    if space.links is None:
        return []
    bridge = space.links & ~space.free
    if not bridge.any():
        return []
    lab = rooms.astype(np.int32).copy()
    cross = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)
    for _ in range(max(1, int(np.ceil(max_gap_m / 2.0 / space.res)))):
        grown = ndi.grey_dilation(lab, footprint=cross)
        new = (lab == 0) & bridge & (grown > 0)
        if not new.any():
            break
        lab[new] = grown[new]
    flow = space.flow if space.flow is not None else np.ones(lab.shape)
    # per pair of regions: traffic and the two pixels of each contact
    contacts: dict[tuple[int, int], list[tuple[float, int, int, int, int]]] = {}
    for axis in (0, 1):
        a = lab[:-1, :] if axis == 0 else lab[:, :-1]
        b = lab[1:, :] if axis == 0 else lab[:, 1:]
        m = (a > 0) & (b > 0) & (a != b)
        js, is_ = np.nonzero(m)
        for j, i in zip(js.tolist(), is_.tolist(), strict=True):
            j2, i2 = (j + 1, i) if axis == 0 else (j, i + 1)
            if not (bridge[j, i] or bridge[j2, i2]):
                continue  # regions touching through free space are separated by a cut already
            la, lb = int(lab[j, i]), int(lab[j2, i2])
            key = (min(la, lb), max(la, lb))
            if known is not None and key in known:
                continue
            contacts.setdefault(key, []).append(
                (float(flow[j, i] + flow[j2, i2]), j, i, j2, i2))
    out: list[tuple[int, int, CriticalPoint]] = []
    half = max(1, int(round(0.45 / space.res)))
    for key in sorted(contacts):
        # seeds 1 / 2, four cell phases each (against the busiest contact): doorway F1
        # +0.012 / +0.014, adjacency F1 +0.005 / +0.001, mean best IoU +0.001 / 0
        c = np.asarray(contacts[key])
        w = c[:, 0] + 1e-9
        mid = (w @ c[:, 1:3]) / w.sum()
        k = int(np.argmin(((c[:, 1:3] - mid) ** 2).sum(axis=1)))
        j, i, j2, i2 = (int(v) for v in c[k, 1:])
        dj, di = j2 - j, i2 - i  # unit step across the contact; the doorway runs across it
        q1 = (j - di * half, i + dj * half)
        q2 = (j + di * half, i - dj * half)
        cp = CriticalPoint(p=(j, i), q1=q1, q2=q2,
                           clearance=float(space.res * half), width=float(2 * half * space.res),
                           prominence=0.0, edge=(-1, -1, -1), source="gap")
        out.append((key[0], key[1], cp))
    return out


#: A separate piece of seen space spanning less than this (bounding-box diagonal, metres) is one
#: room (:func:`outside_room_pieces`): the diagonal of a 7 m x 7 m room, larger than an office; a
#: wing of rooms off a corridor spans more.
ROOM_PIECE_M = 10.0

#: A doorway line within this of rejoined floor (metres, city-block) was not seen to narrow
#: there.
REJOINED_REACH_M = 0.45


def near_rejoined(space: Space) -> npt.NDArray[np.bool_] | None:
    """Pixels within ``REJOINED_REACH_M`` of *space*'s rejoined floor (None without any).

    Rejoined floor is inferred from links across a seldom-walked lane's gaps
    (:func:`movement_space`), so its outline is where the inference stopped, not where people
    squeezed through: a narrowing there is no evidence of a door.
    """
    if space.rejoined is None or not space.rejoined.any():
        return None
    # city-block distance: along the raster's rows and columns, as the lanes' pixels join
    steps = ndi.distance_transform_cdt(~space.rejoined, metric="taxicab")
    return np.asarray(steps * space.res <= REJOINED_REACH_M + 1e-9, dtype=bool)


def touches_rejoined(near: npt.NDArray[np.bool_] | None, cp: CriticalPoint) -> bool:
    """Whether doorway line *cp* (its middle or either end) lies on *near*, the pixels of
    :func:`near_rejoined` (None: no rejoined floor)."""
    return near is not None and bool(near[cp.p] or near[cp.q1] or near[cp.q2])


def seen_narrowings(space: Space, doors: Sequence[CriticalPoint]) -> list[CriticalPoint]:
    """*doors* whose line touches no rejoined floor (:func:`near_rejoined`), and those a wall
    crossing or a seat confirms, in their order.

    Examples
    --------
    >>> import numpy as np
    >>> from treadmap.topology.critical import CriticalPoint
    >>> free = np.ones((10, 40), dtype=bool)
    >>> rejoined = np.zeros_like(free)
    >>> rejoined[4:6, 30:34] = True
    >>> space = Space(free=free, res=0.15, rejoined=rejoined)
    >>> def door(i, **kw):
    ...     return CriticalPoint(p=(5, i), q1=(0, i), q2=(9, i), clearance=0.7, width=1.4,
    ...                          prominence=0.0, edge=(-1, -1, -1), **kw)
    >>> [c.p for c in seen_narrowings(space, [door(10), door(28), door(29, walled=True)])]
    [(5, 10), (5, 29)]
    """
    near = near_rejoined(space)
    return [c for c in doors if c.walled or c.seated or not touches_rejoined(near, c)]


def outside_room_pieces(space: Space, doors: list[CriticalPoint], *,
                        max_extent: float = ROOM_PIECE_M) -> list[CriticalPoint]:
    """The doorway lines of *doors* that do not lie in a separate piece of *space* spanning less
    than *max_extent* metres.

    A room whose doorway lies in a dead spot is a piece of seen space of its own, joined to the
    rest across the gap by :func:`gap_doors`. Its bridge tree (:func:`bridge_doors`) is then
    rooted inside the room, so the lanes fanning out from there to the desks — each a bridge
    to one place, off the root — look like rooms off a corridor. A piece no larger than a room
    is one room: its bridges and 2-edge cuts are lanes of it, not doorways. The largest piece
    (the building's corridors) keeps all its doorway lines.

    Examples
    --------
    A corridor lane and, across a dead spot, a room's lanes: a line on the room's lane is
    dropped, the one on the corridor kept.

    >>> import numpy as np
    >>> from treadmap.topology.space import Space
    >>> free = np.zeros((40, 120), dtype=bool)
    >>> free[2:4, 5:115] = True                 # the corridor lane, 16.5 m
    >>> free[8:30, 50:52] = True                # the room's lane, beyond a gap
    >>> line = lambda j, i: CriticalPoint(p=(j, i), q1=(j, i - 1), q2=(j, i + 2),
    ...                                   clearance=0.15, width=0.45, prominence=0.0,
    ...                                   edge=(-1, -1, -1))
    >>> kept = outside_room_pieces(Space(free=free, res=0.15), [line(3, 30), line(20, 50)])
    >>> [c.p for c in kept]
    [(3, 30)]
    """
    lab, n = ndi.label(space.free, structure=FOUR)
    if n < 2:
        return list(doors)
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    main = int(np.argmax(sizes))
    boxes = ndi.find_objects(lab)
    room = np.zeros(n + 1, dtype=bool)
    for k, box in enumerate(boxes, start=1):
        room[k] = k != main and box_extent(box, space.res) < max_extent
    return [c for c in doors if not room[lab[c.p]]]


def _cut_labels(simple: nx.Graph, edges: Sequence[tuple[int, int]]) -> npt.NDArray[np.uint64]:
    """Random cycle-space labels of *edges* (each ``(u, v)`` with ``u < v``), seeded.

    Every edge off a spanning forest gets a random 64-bit label, every forest edge the XOR of
    the labels of the off-forest edges whose cycle runs through it. A set of edges is an edge
    cut exactly when its labels XOR to zero, up to a chance of 2⁻⁶⁴ per set (Pritchard &
    Thurimella, *Fast computation of small cuts via cycle space sampling*, ACM TALG 2011): a
    bridge's label is 0, the two edges of a 2-edge cut have equal labels, and three edges
    whose labels XOR to 0 are a 3-edge cut.

    Examples
    --------
    Three paths from node 0 to node 4, and a pendant edge (a bridge) off node 4:

    >>> g = nx.Graph([(0, 1), (1, 4), (0, 2), (2, 4), (0, 3), (3, 4), (4, 5)])
    >>> edges = sorted((min(u, v), max(u, v)) for u, v in g.edges())
    >>> edges
    [(0, 1), (0, 2), (0, 3), (1, 4), (2, 4), (3, 4), (4, 5)]
    >>> lab = _cut_labels(g, edges)
    >>> int(lab[6]), bool(lab[0] == lab[3]), int(lab[0] ^ lab[1] ^ lab[2]), bool(lab[0] ^ lab[1])
    (0, True, 0, True)

    The bridge is 0, both edges of one path cut node 1 off, the three edges at node 0 cut it
    off, and two of them alone cut nothing.
    """
    index = {e: k for k, e in enumerate(edges)}
    parent: dict[int, int] = {}
    up_edge: dict[int, int] = {}
    order: list[int] = []
    in_forest = np.zeros(len(edges), dtype=bool)
    for root in sorted(simple.nodes):
        if root in parent:
            continue
        parent[root] = -1
        level = [root]
        while level:
            below: list[int] = []
            for u in level:
                order.append(u)
                for v in sorted(simple.adj[u]):
                    if v not in parent:
                        parent[v] = u
                        up_edge[v] = index[(min(u, v), max(u, v))]
                        in_forest[up_edge[v]] = True
                        below.append(v)
            level = below
    label = np.zeros(len(edges), dtype=np.uint64)
    off = np.flatnonzero(~in_forest)
    label[off] = np.random.default_rng(0x7EAD).integers(
        1, np.iinfo(np.uint64).max, size=len(off), dtype=np.uint64, endpoint=True)
    acc = dict.fromkeys(simple.nodes, np.uint64(0))
    for k in off:
        u, v = edges[k]
        acc[u] ^= label[k]
        acc[v] ^= label[k]
    # leaves first: an edge up the forest carries every off-forest label leaving its subtree
    for v in reversed(order):
        if parent[v] >= 0:
            label[up_edge[v]] = acc[v]
            acc[parent[v]] ^= acc[v]
    return label


def _smaller_side(simple: nx.Graph, cut: Collection[tuple[int, int]], a: int, b: int,
                  limit: int) -> frozenset[int] | None:
    """The nodes on the smaller side of the edge cut *cut* (edges ``(u, v)``, ``u < v``)
    between *a* and *b*: both sides grown breadth first in turn until one is complete; None
    when both pass *limit* nodes first, or *a* and *b* stay joined."""
    sides = ({a}, {b})
    fronts = ([a], [b])
    while True:
        for s in (0, 1):
            grown: list[int] = []
            for u in fronts[s]:
                for v in simple.adj[u]:
                    if v in sides[s] or (min(u, v), max(u, v)) in cut:
                        continue
                    if v in sides[1 - s]:
                        return None
                    sides[s].add(v)
                    grown.append(v)
            if not grown:
                return frozenset(sides[s])
            fronts[s][:] = grown
            if len(sides[0]) > limit and len(sides[1]) > limit:
                return None


#: A room with three doors spans at most this between them (metres): the openings of a 3-edge
#: cut lie this close together (:func:`triple_doors`; 8 m lost rooms, 16 m found no more).
TRIPLE_REACH_M = 12.0


def triple_doors(
    g: nx.MultiGraph, skel: Skeleton, space: Space, *, min_extent: float = 2.0,
    door_offset: float | None = 1.0, max_side_frac: float = 0.5,
    reach: float = TRIPLE_REACH_M, max_width: float | None = None,
) -> list[CriticalPoint]:
    """Doorways of rooms with three openings that someone sits in: 3-edge cuts of the lanes.

    A room with one door hangs off the rest of the building by a bridge of the refined
    skeleton graph (:func:`bridge_doors`); a room with three doors — a meeting room between
    two corridors and its neighbour, an office walked through — by three lanes, one through
    each door. The cuts are found as triples of edges whose cycle-space labels XOR to zero
    (:func:`_cut_labels`), their openings at most *reach* metres apart. Three lanes also cut
    off pieces of a corridor walked in parallel lanes, or part of a loop of lanes round a
    table, so the side cut off must be a room: it spans *min_extent* (:meth:`_Side.room_sized`)
    and its lanes reach at least half that beyond the way between its openings (a corridor
    stretch runs from one to the next), it holds at most *max_side_frac* of all lanes, and
    **someone sits in it** (lane dwell at least :data:`SEAT_RATIO` times its median): people
    sit in rooms, not in corridors. Smaller rooms are taken first and a lane belongs to one
    room only. Each doorway lies on its lane *door_offset* metres from the outer end (the way
    a lane leaves a corridor's centre line), no wider than *max_width*
    (:func:`_door_on`); the three lie pairwise at least *min_extent* apart, which three
    lanes round one table need not.

    Parameters
    ----------
    g : networkx.MultiGraph
        Skeleton graph of linked space (:func:`treadmap.topology.graph.skeleton_graph`).
    skel : Skeleton
        The skeleton and its clearance.
    space : Space
        Linked space with its dwell layer (none: no doorways).
    min_extent, door_offset, max_side_frac, max_width : float, keyword-only
        The room's least span and the doors' spacing (metres), the doorway's offset along
        its lane, the largest share of all lanes a room holds, the widest doorway line.
    reach : float, keyword-only
        The three openings lie at most this far apart, metres.

    Returns
    -------
    list of CriticalPoint
        Three per room found, sorted by pixel.
    """
    if g.number_of_edges() == 0 or space.dwell is None:
        return []
    res = space.res
    nx_ = space.shape[1]
    dw = _lane_dwell(space)
    cl = skel.clearance.ravel()
    simple = nx.Graph()
    for u, v, d in sorted(refine(g).edges(data=True),
                          key=lambda e: (e[0], e[1], e[2]["length"])):
        if u == v or simple.has_edge(u, v):
            continue
        simple.add_edge(u, v, pixels=d["pixels"], length=d["length"],
                        side=_edge_side(d["pixels"], nx_, res, dw, d["length"], cl))
    if simple.number_of_edges() < 4:
        return []
    edges = sorted((min(u, v), max(u, v)) for u, v in simple.edges())
    label = _cut_labels(simple, edges)
    live = np.flatnonzero(label != 0)  # bridges are no part of a minimal 3-edge cut
    if len(live) < 3:
        return []
    mid = np.array([divmod(int(simple.edges[e]["pixels"][len(simple.edges[e]["pixels"]) // 2]),
                           nx_) for e in edges], dtype=np.float64)
    pairs = cKDTree(mid[live]).query_pairs(reach / res, output_type="ndarray")
    if len(pairs) == 0:
        return []
    a_k, b_k = live[pairs[:, 0]], live[pairs[:, 1]]
    want = label[a_k] ^ label[b_k]
    by_label = np.argsort(label, kind="stable")
    sorted_label = label[by_label]
    start = np.searchsorted(sorted_label, want)
    # equal labels are a 2-edge cut, which makes no doorway: their XOR 0 is no third edge
    hit = (want != 0) & (start < len(label))
    hit[hit] = sorted_label[start[hit]] == want[hit]
    triples: set[tuple[int, int, int]] = set()
    for a, b, x, k in zip(a_k[hit], b_k[hit], want[hit], start[hit], strict=True):
        while k < len(label) and sorted_label[k] == x:
            c = int(by_label[k])
            if np.hypot(*(mid[c] - mid[a])) * res <= reach and \
                    np.hypot(*(mid[c] - mid[b])) * res <= reach:
                lo, md, hi = sorted((int(a), int(b), c))
                triples.add((lo, md, hi))
            k += 1
    lanes = np.unique(np.concatenate([d["pixels"] for _, _, d in simple.edges(data=True)]))
    seat = SEAT_RATIO * float(np.median(dw[lanes]))
    total = sum((d["side"].length for _, _, d in simple.edges(data=True)), 0.0)
    limit = max(8, simple.number_of_nodes() // 2)
    seen: set[frozenset[int]] = set()
    found: list[tuple[float, tuple[tuple[int, int], ...], frozenset[int]]] = []
    for t in sorted(triples):
        cut = tuple(edges[k] for k in t)
        nodes = _smaller_side(simple, set(cut), cut[0][0], cut[0][1], limit)
        if nodes is None or len(nodes) < 2 or nodes in seen:
            continue
        seen.add(nodes)
        side = _Side()
        for u in nodes:
            for v, d in simple.adj[u].items():
                if u < v and v in nodes:
                    side.add(d["side"])
        # a room whose doors lie within *reach* of each other spans at most twice that
        if side.length > max_side_frac * total or side.peak < seat \
                or not side.room_sized(res, min_extent) or side.extent(res) > 2.0 * reach:
            continue
        ins = [e[0] if e[0] in nodes else e[1] for e in cut]
        if _reach_beyond_way(simple, nodes, ins, nx_) * res < min_extent / 2:
            continue
        found.append((side.length, cut, nodes))
    found.sort(key=lambda f: (f[0], f[1]))
    taken: set[int] = set()
    out: list[CriticalPoint] = []
    for _, cut, nodes in found:
        if nodes & taken:
            continue
        doors: list[CriticalPoint] = []
        for e in cut:
            pix = simple.edges[e]["pixels"]
            inner = e[0] if e[0] in nodes else e[1]
            if int(pix[0]) == inner:
                pix = pix[::-1]
            cp = _door_on(pix, skel, space, offset=door_offset, max_width=max_width)
            if cp is not None:
                doors.append(cp)
        if len(doors) != 3 or min(
                np.hypot(x.p[0] - y.p[0], x.p[1] - y.p[1])
                for k, x in enumerate(doors) for y in doors[k + 1:]) * res < min_extent:
            continue
        taken |= nodes
        out += doors
    out.sort(key=lambda c: c.p)
    return out


def _reach_beyond_way(g: nx.Graph, nodes: set[int] | frozenset[int], ports: list[int],
                      nx_: int) -> float:
    """How far (pixels) the lanes of *nodes* reach from the way between its openings *ports*.

    The way through is the union of the shortest lane paths inside *nodes* from the first port
    to each other one; a corridor stretch between junctions stays within its width of it, a
    room reaches out to desks and seats."""
    sub = g.subgraph(nodes)
    pix = [np.asarray(d["pixels"]) for _, _, d in sub.edges(data=True)]
    if not pix:
        return 0.0
    allp = np.unique(np.concatenate(pix))
    way_parts = [np.asarray([ports[0]], dtype=np.int64)]
    if ports[0] in sub:
        dist = nx.single_source_dijkstra_path(sub, ports[0], weight="length")
        for q in ports[1:]:
            path = dist.get(q)
            if path is None or len(path) < 2:
                continue
            way_parts += [np.asarray(sub.edges[u, v]["pixels"])
                          for u, v in zip(path, path[1:], strict=False)]
    way = np.unique(np.concatenate(way_parts))
    wj, wi = np.divmod(way, nx_)
    aj, ai = np.divmod(allp, nx_)
    d, _ = cKDTree(np.column_stack([wj, wi])).query(np.column_stack([aj, ai]))
    return float(np.max(d))


#: A place seen only where people sit (:func:`sitting_places`) lies at least this far from every
#: walked lane, metres: across a wall (people keep about 0.3 m off each face of it), not beside
#: a lane of the same room.
PLACE_CLEARANCE_M = 0.8
#: Specks of such a place closer than this to each other are one place (desks of one room), m.
PLACE_JOIN_M = 1.0
#: A place holds at least this many times the building's mean sightings per seen cell.
PLACE_MIN_DWELL = 1.0
#: A place's region keeps this far from walked space (the wall between them), metres.
PLACE_MARGIN_M = 0.3


def sitting_places(seen: Space, kept: Space, rooms: npt.NDArray[np.int32], *,
                   min_area_m2: float = 0.5) -> npt.NDArray[np.int32]:
    """Rooms seen only where people sit: specks of sightings far from every walked lane.

    At walking pace the sightings of a person entering a room fall further apart than the
    Linkage Length (paper §4), so a room people walk into briskly and sit in has no lanes:
    only the specks where they sit (and a few isolated steps) are seen. The speck filter
    drops them, and the room would be lost into whatever region lies beyond its wall. Specks
    of *seen* that *kept* dropped, within :data:`PLACE_JOIN_M` of each other, are one place
    when they hold at least :data:`PLACE_MIN_DWELL` × the mean sightings of a seen cell and
    lie at least :data:`PLACE_CLEARANCE_M` from all kept space. Each place becomes a region
    of its own: its specks widened by half :data:`PLACE_JOIN_M` (one piece), on pixels no
    region holds and at least :data:`PLACE_MARGIN_M` from walked space.

    Parameters
    ----------
    seen : Space
        Linked space before the speck filter, with its dwell layer.
    kept : Space
        The same space after it (what the regions were found on).
    rooms : numpy.ndarray of int32
        The regions found (0: none).
    min_area_m2 : float, keyword-only
        The smallest place region kept.

    Returns
    -------
    numpy.ndarray of int32
        *rooms* with one new label per place (labels after the largest one); *rooms* itself
        when there is none.

    Examples
    --------
    A lane along a wall (a corridor) and, 1.5 m away behind the wall, two desks where people
    sit: a room of its own. A speck beside the lane is no place.

    >>> import numpy as np
    >>> from treadmap.topology.space import Space
    >>> free = np.zeros((40, 60), dtype=bool)
    >>> free[5:7, 5:55] = True
    >>> dwell = np.zeros(free.shape)
    >>> dwell[5:7, 5:55] = 10.0
    >>> for j, i in ((18, 20), (18, 24), (8, 40)):
    ...     free[j, i] = True
    ...     dwell[j, i] = 500.0
    >>> seen = Space(free=free, res=0.15, dwell=dwell)
    >>> kept = Space(free=free & (np.arange(40)[:, None] < 7), res=0.15, dwell=dwell)
    >>> rooms = kept.free.astype(np.int32)
    >>> out = sitting_places(seen, kept, rooms, min_area_m2=0.1)
    >>> int(out.max()), int(out[18, 22])
    (2, 2)
    >>> int(out[8, 40])
    0
    """
    if seen.dwell is None:
        return rooms
    dropped = seen.free & ~kept.free
    if not dropped.any() or not kept.free.any():
        return rooms
    res = kept.res
    far = ndi.distance_transform_edt(~kept.free) * res
    seen_cells = int((seen.dwell > 0).sum())
    min_dwell = PLACE_MIN_DWELL * float(seen.dwell.sum()) / max(seen_cells, 1)
    r = max(1, int(round(PLACE_JOIN_M / 2.0 / res)))
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    groups, n = ndi.label(ndi.binary_dilation(dropped, structure=yy * yy + xx * xx <= r * r),
                          structure=np.ones((3, 3), dtype=bool))
    # per group, at once: its specks' distance to walked space and their sightings
    specks_of = np.where(dropped, groups, 0)
    index = np.arange(1, n + 1)
    nearest = np.asarray(ndi.minimum(far, specks_of, index))
    held_dwell = np.asarray(ndi.sum(seen.dwell, specks_of, index))
    boxes = ndi.find_objects(groups)
    out = rooms.copy()
    label = int(rooms.max()) + 1
    for k in index[(nearest >= PLACE_CLEARANCE_M) & (held_dwell >= min_dwell)].tolist():
        box = boxes[k - 1]
        assert box is not None
        group = groups[box] == k
        specks = group & dropped[box]
        region = group & (out[box] == 0) & (far[box] >= PLACE_MARGIN_M)
        # the piece holding the specks (the margin may cut off a rim)
        pieces, _ = ndi.label(region, structure=FOUR)
        held = np.bincount(pieces[specks], minlength=int(pieces.max()) + 1)
        held[0] = 0
        region = pieces == int(np.argmax(held))
        if not held.any() or region.sum() * res * res < min_area_m2:
            continue
        out[box][region] = label
        label += 1
    return out


def merge_wide_openings(rooms: npt.NDArray[np.int32], res: float, *,
                        max_door_m: float,
                        apart: Collection[tuple[int, int]] = ()) -> list[tuple[int, int]]:
    """Pairs of regions to merge because they touch along more than a door's width.

    A doorway is narrow (paper §5: a critical line no wider than a door); two regions of linked
    space that share a boundary of free space longer than *max_door_m* are parts of one room
    split at a branching of its lanes, not two rooms behind a door. The contact length is the
    span (bounding-box diagonal plus one pixel) of the pixels of either side touching the other.
    Pairs ``(a, b)`` with ``a < b`` in *apart* stay apart: a wall is known between them (a
    doorway where a lane leaves a corridor through a wall,
    :func:`treadmap.topology.walked.wall_confirmed`), so they touch at that door and
    somewhere else, not along one wide opening. Returns ``(keep, drop)`` label pairs in the
    order they are to be applied.
    """
    span: dict[tuple[int, int], list[int]] = {}
    for axis in (0, 1):
        a = rooms[:-1, :] if axis == 0 else rooms[:, :-1]
        b = rooms[1:, :] if axis == 0 else rooms[:, 1:]
        m = (a > 0) & (b > 0) & (a != b)
        js, is_ = np.nonzero(m)
        la, lb = a[m], b[m]
        for j, i, x, y in zip(js.tolist(), is_.tolist(), la.tolist(), lb.tolist(), strict=True):
            key = (min(x, y), max(x, y))
            box = span.setdefault(key, [j, j, i, i])
            j2, i2 = (j + 1, i) if axis == 0 else (j, i + 1)
            box[0] = min(box[0], j, j2)
            box[1] = max(box[1], j, j2)
            box[2] = min(box[2], i, i2)
            box[3] = max(box[3], i, i2)
    parent: dict[int, int] = {}

    def find(x: int) -> int:
        while parent.get(x, x) != x:
            x = parent[x]
        return x

    out: list[tuple[int, int]] = []
    for key in sorted(span):
        box = span[key]
        # the two rows/cols of the contact pairs add one pixel across the boundary
        length = float(np.hypot(box[1] - box[0], box[3] - box[2])) * res
        if length <= max_door_m or key in apart:
            continue
        ra, rb = find(key[0]), find(key[1])
        if ra == rb:
            continue
        keep, drop = min(ra, rb), max(ra, rb)
        parent[drop] = keep
        out.append((keep, drop))
    return out


#: Rooms do not overlap (:func:`merge_overlapping_rooms`): two regions whose lanes' boxes are both
#: at most this large (m², a large office) ...
OVERLAP_ROOM_M2 = 60.0
#: ... and overlap by at least this share of the smaller box are one room. On the 14 dev plans
#: (four cell phases; seeds 1 / 2; at most 2 doorways out; measured before the leaf and depth
#: tests below) 40 m² gained 0.008 / 0.006 mean best IoU, 60 m² 0.011 / 0.008, 100 m² 0.011 /
#: 0.009 with more adjacency F1 lost (-0.002 / -0.005); at 60 m² a share of 0.2 gained 0.013 /
#: 0.009 but lost adjacency F1 (-0.003 / -0.007).
OVERLAP_SHARE = 0.3
#: ... and, along each axis, by at least this much (metres) or across the whole of one box: a
#: room's lanes reach through its door into the box of the corridor's piece beyond by the
#: wall's thickness and a lane's wobble (0.3-0.5 m in the drift scenario's building, whose
#: corridor pieces, 1.1 m wide, its rooms took in without this test), where lanes of one room
#: cross each other's boxes by metres or lie across them. On the dev plans no figure moves by
#: more than 0.002 with it; as a plain depth on both axes, 1.0 m and 1.5 m lost mean best IoU.
OVERLAP_DEPTH_M = 0.75
#: ... unless the regions so joined have more doorways than this to other regions: a corridor's
#: piece with a room's lane in its box is a hub, and taking the room into it makes the hub that
#: room (at 40 m²: adjacency F1 -0.002 / -0.008 with no bound, 3 doorways -0.002 / -0.005,
#: 2 doorways 0 / -0.002).
OVERLAP_MAX_DOORS = 2


def merge_overlapping_rooms(rooms: npt.NDArray[np.int32], doors: Sequence[tuple[int, int]],
                            res: float, *, max_box_m2: float = OVERLAP_ROOM_M2,
                            min_share: float = OVERLAP_SHARE,
                            min_depth: float = OVERLAP_DEPTH_M,
                            max_doors: int = OVERLAP_MAX_DOORS) -> list[tuple[int, int]]:
    """Pairs of regions to merge because their lanes' boxes overlap like one room's.

    Lanes from a room's door fan out to its desks; where they fork, a bridge of the skeleton
    graph can cut off a branch as a room of its own (:func:`bridge_doors`), and the room is
    split into regions whose lanes cross each other's extent. Rooms are disjoint: the boxes of
    two rooms' lanes meet at most along a wall. Two regions *a*, *b* joined by a doorway of
    *doors* are one room when both boxes (pixel rows and columns spanned by their labels in
    *rooms*, which the cells' alignment with the walls keeps along them) are at most
    *max_box_m2*, every other region the smaller's doorways lead to is a neighbour of the larger
    or lies partly in its box (a lane cut off where it forks is a leaf, and where it forks again
    its branches stay in the room's box; a piece with doorways on two sides, to regions apart, is
    a way through, a corridor's piece), and their
    intersection is at least *min_share* of the smaller and, along each axis, *min_depth*
    metres or the whole of one box (a room's lanes reach a little way through its door into the
    box beyond; lanes of one room cross each other's boxes). Pairs are
    judged on the regions as given, not as merged (a merged box grows and would swallow its
    neighbours); each connected group of pairs is merged into its lowest label unless it has
    more than *max_doors* doorways to regions outside it (a hub, say a corridor's piece with a
    room's lane in its box, not a room).

    Parameters
    ----------
    rooms : int array
        Region labels (0: no region).
    doors : sequence of (int, int)
        The two region labels each doorway joins, one pair per doorway.
    res : float
        Pixel size, metres.
    max_box_m2, min_share, min_depth, max_doors : keyword-only
        See above (module constants ``OVERLAP_ROOM_M2``, ``OVERLAP_SHARE``,
        ``OVERLAP_DEPTH_M``, ``OVERLAP_MAX_DOORS``).

    Returns
    -------
    list of (int, int)
        ``(keep, drop)`` label pairs in the order they are to be applied.

    Examples
    --------
    A room's lanes along two of its walls (region 1) and a lane across it to a desk, cut off
    where it forks (region 2), are one room; a lane off to a second room (3) stays apart:

    >>> import numpy as np
    >>> rooms = np.zeros((40, 60), dtype=np.int32)
    >>> rooms[5:7, 5:35] = 1
    >>> rooms[5:35, 5:7] = 1
    >>> rooms[20:22, 10:30] = 2
    >>> rooms[5:35, 40:42] = 3
    >>> merge_overlapping_rooms(rooms, [(1, 2), (1, 3)], 0.2)
    [(1, 2)]

    A hub is not a room: with three doorways to regions beyond, the pair stays apart.

    >>> merge_overlapping_rooms(rooms, [(1, 2), (1, 3), (1, 4), (2, 5)], 0.2)
    []
    """
    boxes = ndi.find_objects(rooms)

    def box_of(label: int) -> tuple[slice, slice] | None:
        return boxes[label - 1] if 0 < label <= len(boxes) else None

    def area(box: tuple[slice, slice]) -> float:
        return float((box[0].stop - box[0].start) * (box[1].stop - box[1].start)) * res * res

    def meet(p: tuple[slice, slice] | None, q: tuple[slice, slice] | None) -> bool:
        return p is not None and q is not None and all(
            min(sp.stop, sq.stop) > max(sp.start, sq.start) for sp, sq in zip(p, q, strict=True))

    beside: dict[int, set[int]] = {}
    for a, b in doors:
        if a != b and a > 0 and b > 0:
            beside.setdefault(a, set()).add(b)
            beside.setdefault(b, set()).add(a)
    pairs = nx.Graph()
    for a, b in doors:
        ba, bb = box_of(a), box_of(b)
        if a == b or ba is None or bb is None:
            continue
        size_a, size_b = area(ba), area(bb)
        # the smaller's other doorways stay in the room: in the drift scenario's building, after a
        # door closed, a corridor's piece (doorways to both rooms, whose boxes only touch) went
        # into the room beside it without this test. Taking in leaves only (the rule before):
        # mean best IoU -0.002 / -0.001 (seeds 1 / 2, four cell phases each), recall alike
        minor, major = (a, b) if size_a <= size_b else (b, a)
        if any(t not in beside[major] and not meet(box_of(t), box_of(major))
               for t in beside[minor] - {major}):
            continue
        small = min(size_a, size_b)
        if max(size_a, size_b) >= max_box_m2 or small <= 0.0:
            continue
        over = [min(sa.stop, sb.stop) - max(sa.start, sb.start)
                for sa, sb in zip(ba, bb, strict=True)]
        # along each axis: deeper than a lane reaches through a door, or across one box
        if any(n * res < min_depth and n < min(sa.stop - sa.start, sb.stop - sb.start)
               for n, sa, sb in zip(over, ba, bb, strict=True)):
            continue
        if over[0] * over[1] * res * res > min_share * small:
            pairs.add_edge(min(a, b), max(a, b))
    group = {n: min(c) for c in nx.connected_components(pairs) for n in c}
    outward = Counter(g for a, b in doors if a > 0 and b > 0
                      for ga, gb in [(group.get(a, a), group.get(b, b))] if ga != gb
                      for g in (ga, gb))
    return [(group[n], n) for n in sorted(group)
            if n != group[n] and outward[group[n]] <= max_doors]


#: Trusted links rejoining a seldom-walked lane (:func:`~treadmap.topology.linked.rejoined_lanes`)
#: carry at least this share of the strongest traffic within a metre, and bridge gaps this many
#: cells wide (a walker sighted every second at 1.2 m/s leaves gaps of a cell or two).
REJOIN_SHARE = 0.5
REJOIN_CELLS = 1
#: A piece of seen space this large (m²) is walked floor, smaller ones are specks (the speck
#: filter's default room area, ``min_room_area``).
WALKED_PIECE_M2 = 1.0


def movement_space(ld: LinkageDiagram, *, min_sightings: int = 1, share: float = 0.0) -> Space:
    """Free space for movement mode: every seen cell and every linked edge (paper Fig. 8).

    Ingest quarantines reflection spikes (:func:`treadmap.ingest.reflection_spikes`) and
    speed outliers before the Linkage Diagram is built, so a single sighting is a place
    someone stood and a thresholded link is a step someone took: both are free space, as in
    the paper's Linkage Diagram (linked cells are free; a wall is a pair of walked cells with
    no link between them, Fig. 5). The stricter options of
    :func:`~treadmap.topology.linked.free_space_estimate` (repeated sightings, locally strong
    links) were a defence against reflections linked out and back; on cleaned sightings they
    only erase the seldom-walked lanes into rooms, i.e. the rooms themselves.

    A room seldom entered is seen as specks of a broken lane; the trusted links across its gaps
    rejoin them (:func:`~treadmap.topology.linked.rejoined_lanes`; ``REJOIN_SHARE``,
    ``REJOIN_CELLS``), and those pixels are the space's ``rejoined`` layer, where no doorway
    is placed (:func:`seen_narrowings`). On the 14 dev plans (seeds 1 / 2), with the shortcut
    limit of :func:`~treadmap.topology.linked.rejoined_lanes` and the root choice of
    :func:`_hubs`, this raised mean best IoU from 0.690 to 0.710 / 0.692 to 0.702 and recall by
    0.006 / 0.005 (lab_a, whose offices are entered a few times a week: 0.51 to 0.62 on seed
    1); doorway F1 moved +0.010 / -0.005. Half the local traffic (``REJOIN_SHARE``) did better
    than 0.3 (doorway F1 0.493 / 0.490, before the shortcut limit) and no worse than 0.6;
    bridging two cells did worse (mean best IoU 0.702 / 0.701).
    """
    seen = free_space_estimate(ld, min_sightings=min_sightings, share=share)
    bridged = free_space_estimate(ld, min_sightings=min_sightings, share=REJOIN_SHARE,
                                  bridge_cells=REJOIN_CELLS)
    rejoined = rejoined_lanes(seen, bridged, min_area_m2=WALKED_PIECE_M2)
    if not rejoined.any():
        return seen
    return replace(seen, free=seen.free | rejoined, rejoined=rejoined)
