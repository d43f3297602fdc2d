"""Corridor-mouth cuts for map mode (issue 4 §8).

A narrow dead-end corridor (or a deep narrow alcove) opening into a wide hall leaves no clearance
minimum at its mouth: along the skeleton, clearance only grows from the corridor's far end into
the hall, so the critical lines of paper §5 (Fig. 11) never separate them.  Room-segmentation
ground truths and peers do: MAORIS (Mielle et al., ICRA 2018) grows regions of similar
distance-transform value, so a narrow space stays apart from the wide one it opens into.

We use the same quantity, the *local thickness* (the radius of the largest disc inside free space
that covers a pixel; Hildebrand & Rüegsegger 1997), at one threshold per region:

1. For a region of largest clearance ``ρ``, the *body* is the union of the discs of radius
   ``ρ / door_ratio`` centred where the clearance reaches it — the morphological opening of the
   region — and what the body leaves are the region's narrow parts: narrower than the body by the
   bottleneck ratio that makes a doorway (:data:`treadmap.topology.pipeline.DEFAULT_DOOR_RATIO`).
2. A narrow part is a space of its own when it is large enough to be a room (``min_room_area``),
   shaped like a corridor (area at least ``CORRIDOR_ELONGATION`` times its width squared, the
   corridor test of :mod:`treadmap.topology.pipeline`) and touches the body at one mouth only
   (a dead end: a passage joining the body at two places is part of a loop round the body).
3. It becomes its own region; the mouth (the line across its contact with the body) becomes a
   doorway.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi

from treadmap.topology.critical import CriticalPoint
from treadmap.topology.mapmode_walls import repartition
from treadmap.topology.pipeline import CORRIDOR_ELONGATION
from treadmap.topology.regions import Partition
from treadmap.topology.space import FOUR, within

#: Narrowest corridor looked for (metres).
MIN_CORRIDOR_M = 0.6
#: Successive disc radii of the opening grow by this factor.
SCALE_STEP = 1.25
_EIGHT = np.ones((3, 3), dtype=bool)


def _mouth_line(contact: npt.NDArray[np.bool_], off: tuple[int, int],
                clearance: float, res: float) -> CriticalPoint:
    """A critical line across a mouth: its two farthest contact pixels and their middle."""
    js, is_ = np.nonzero(contact)
    pts = np.stack([js, is_], 1)
    # the farthest pair, from the pixel farthest from the centroid (exact enough for a line)
    c = pts.mean(axis=0)
    a = pts[int(np.argmax(((pts - c) ** 2).sum(1)))]
    b = pts[int(np.argmax(((pts - a) ** 2).sum(1)))]
    q1 = (int(a[0]) + off[0], int(a[1]) + off[1])
    q2 = (int(b[0]) + off[0], int(b[1]) + off[1])
    mid = pts[int(np.argmin(((pts - (a + b) / 2.0) ** 2).sum(1)))]
    p = (int(mid[0]) + off[0], int(mid[1]) + off[1])
    return CriticalPoint(p=p, q1=q1, q2=q2, clearance=clearance,
                         width=float(np.hypot(a[0] - b[0], a[1] - b[1])) * res, prominence=0.0,
                         edge=(-1, -1, -1), source="mouth")


def body_of(region: npt.NDArray[np.bool_], clearance_px: npt.NDArray[np.float64],
            tau: float) -> npt.NDArray[np.bool_]:
    """The part of *region* covered by free discs of radius *tau* (pixels) centred in it: the
    morphological opening, computed from the clearance (*clearance_px*, pixels)."""
    centres = region & (clearance_px >= tau)
    if not centres.any():
        return centres
    return region & within(centres, tau)


def corridor_mouths(clearance: npt.NDArray[np.float64], part: Partition, res: float, *,
                    door_ratio: float, min_room_area: float,
                    elongation: float = CORRIDOR_ELONGATION) -> Partition:
    """Split dead-end corridors off the wide regions they open into (module docstring).

    Parameters
    ----------
    clearance : float array
        Clearance (metres) of every pixel, 0 on obstacles
        (:attr:`treadmap.topology.skeleton.Skeleton.clearance`).
    part : Partition
        Regions so far; returned unchanged when no region has a corridor to split off.
    res : float
        Metres per pixel.
    door_ratio, min_room_area, elongation : float, keyword-only
        The bottleneck ratio, the smallest room (m²) and the corridor elongation.
    """
    rooms = part.rooms
    new = rooms.copy()
    nxt = int(rooms.max()) + 1
    mouths: list[CriticalPoint] = []
    min_px = min_room_area / (res * res)
    for lb, box in enumerate(ndi.find_objects(rooms), start=1):
        if box is None:
            continue
        # a margin so that discs of the body are not clipped by the box
        m = int(np.ceil(float(clearance[box].max()) / res)) + 2
        j0, i0 = max(box[0].start - m, 0), max(box[1].start - m, 0)
        sl = (slice(j0, box[0].stop + m), slice(i0, box[1].stop + m))
        region = rooms[sl] == lb
        if region.sum() < 2 * min_px:
            continue
        cpx = clearance[sl] / res
        rho = float(cpx[region].max())
        tau = door_ratio * MIN_CORRIDOR_M / 2.0 / res
        while tau <= rho:
            body = body_of(region, cpx, tau)
            lab, n = ndi.label(region & ~body, structure=FOUR)
            sizes = np.bincount(lab.ravel(), minlength=n + 1)
            grown = ndi.binary_dilation(body, structure=FOUR)
            for k in np.flatnonzero(sizes >= min_px).tolist():
                if k == 0:
                    continue
                piece = lab == k
                c_k = float(cpx[piece].max()) + 0.5
                width = 2.0 * c_k
                if width * res < MIN_CORRIDOR_M or door_ratio * c_k > tau:
                    continue  # a strip along a wall, or not narrower than the body
                if sizes[k] < elongation * width * width:
                    continue  # not corridor-shaped: a corner or an end of the room itself
                contact = piece & grown
                _, n_mouths = ndi.label(contact, structure=_EIGHT)
                if n_mouths != 1:
                    continue  # joins the body at two places: part of a loop, or no mouth
                mouth = _mouth_line(contact, (j0, i0), c_k * res, res)
                if mouth.width > 2.0 * door_ratio * width * res:
                    continue  # runs along the body: a strip beside it, not a passage off it
                view = new[sl]
                view[piece] = nxt
                nxt += 1
                region &= ~piece
                mouths.append(mouth)
            tau *= SCALE_STEP
    if not mouths:
        return part
    return repartition(part, new, mouths)


def merge_corridor_runs(clearance: npt.NDArray[np.float64], part: Partition, res: float, *,
                        door_ratio: float,
                        elongation: float = CORRIDOR_ELONGATION) -> Partition:
    """Join corridor pieces that a doorway separates although the corridor runs on through it.

    Two corridor-shaped regions (area at least *elongation* times the square of their width,
    the corridor test of :mod:`treadmap.topology.pipeline`) meeting at an opening that is not a
    bottleneck for the narrower of them — at least ``1 / door_ratio`` of its width — are one
    corridor: a door is narrower than the corridor it leads off; a corridor's own
    continuation, or a junction with another corridor, is not.  Room-segmentation ground
    truths keep a corridor network whole.
    """
    rooms = part.rooms
    n = int(rooms.max()) + 1
    area = np.bincount(rooms.ravel(), minlength=n).astype(np.float64) * res * res
    maxc = np.zeros(n)
    np.maximum.at(maxc, rooms.ravel(), clearance.ravel())
    width = 2.0 * maxc
    corridor = area >= elongation * width * width
    corridor[0] = False
    lut = np.arange(n, dtype=np.int32)
    for k in part.doors:
        c = part.cuts[k]
        # a cut names candidate regions; the corridor test is on the regions they belong to
        a, b = part.ends(c)
        if not (corridor[a] and corridor[b]):
            continue
        if door_ratio * c.point.width < min(width[a], width[b]):
            continue  # a bottleneck of the corridor: a door in it
        la, lb = int(lut[a]), int(lut[b])
        if la != lb:
            lut[lut == max(la, lb)] = min(la, lb)
    if bool((lut == np.arange(n)).all()):
        return part
    return repartition(part, lut[rooms], [])
