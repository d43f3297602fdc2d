"""A location-sensor model in front of the simulated people, defaults like the Bat system.

Harle & Hopper (PerCom 2003, §2–3) use the Bat ultrasonic system: tags worn by people are
located at about 1 Hz each, 95 % of positions within 3 cm, with occasional reflections far off,
short obstruction gaps where a body blocks the signal, and dead spots where no receiver sees the
tag (near walls, some doorways). :func:`observe` turns a person's true track into such sightings;
:func:`dead_zones` draws the dead-spot raster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi

from treadmap.simulate.geometry import disk

FloatArray = npt.NDArray[np.float64]
BoolMask = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorModel:
    """Parameters of the simulated location system (defaults: a Bat-like system).

    Attributes
    ----------
    rate_hz : float
        Sighting rate per person.
    jitter : float
        Uniform jitter of each inter-sighting interval, as a fraction of the period.
    error_r95_m : float
        Radius holding 95 % of the horizontal position errors (isotropic Gaussian error).
    outlier_rate : float
        Probability that a sighting is a reflection, ``outlier_min_m``–``outlier_max_m`` off.
    gap_rate_per_hour, gap_mean_s, gap_max_s : float
        Obstruction gaps: Poisson starts per person-hour, exponential length (≥ 1 s, ≤ max).
    wall_dead_m, wall_dead_fraction : float
        Dead spots: a smooth random share ``wall_dead_fraction`` of the space within
        ``wall_dead_m`` of a wall or obstacle reports nothing.
    doorway_dead_fraction, doorway_dead_radius_m : float
        Share of doorways (when known) covered by a dead disk of that radius.
    z_standing_m, z_seated_m, z_person_sd_m, z_noise_sd_m : float
        Height of a worn tag standing/seated, per-person spread, per-sighting noise.
    """

    rate_hz: float = 1.0
    jitter: float = 0.2
    error_r95_m: float = 0.03
    outlier_rate: float = 0.002
    outlier_min_m: float = 1.0
    outlier_max_m: float = 5.0
    gap_rate_per_hour: float = 6.0
    gap_mean_s: float = 3.0
    gap_max_s: float = 20.0
    wall_dead_m: float = 0.35
    wall_dead_fraction: float = 0.25
    doorway_dead_fraction: float = 0.25
    doorway_dead_radius_m: float = 0.5
    z_standing_m: float = 1.2
    z_seated_m: float = 0.85
    z_person_sd_m: float = 0.04
    z_noise_sd_m: float = 0.015

    @property
    def sigma_m(self) -> float:
        """Per-axis standard deviation giving ``error_r95_m`` (Rayleigh: r95 = σ·√(−2 ln 0.05))."""
        return self.error_r95_m / math.sqrt(-2.0 * math.log(0.05))

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first out-of-range parameter."""
        checks = {
            "rate_hz": self.rate_hz > 0,
            "jitter": 0 <= self.jitter < 1,
            "error_r95_m": self.error_r95_m >= 0,
            "outlier_rate": 0 <= self.outlier_rate <= 1,
            "outlier_max_m": self.outlier_max_m >= self.outlier_min_m >= 0,
            "gap_rate_per_hour": self.gap_rate_per_hour >= 0,
            "gap_mean_s": self.gap_mean_s > 0,
            "wall_dead_fraction": 0 <= self.wall_dead_fraction <= 1,
            "doorway_dead_fraction": 0 <= self.doorway_dead_fraction <= 1,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"sensor parameter {name}={getattr(self, name)!r} out of range")


@dataclass(frozen=True, slots=True)
class Track:
    """A person's true movement over one presence interval, as pieces of polylines.

    Within a piece the position is the linear interpolation of the vertices; between pieces
    (a break) nothing is observed. ``seated[i]`` is the posture over ``[t[i], t[i+1])``.
    """

    t: FloatArray
    x: FloatArray
    y: FloatArray
    seated: BoolMask
    piece_start: FloatArray
    piece_end: FloatArray


@dataclass(frozen=True, slots=True)
class Sightings:
    """Observed sightings of one person (times in seconds of the simulation clock)."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    z: FloatArray
    outlier: BoolMask
    seated: BoolMask


def observe(
    track: Track,
    *,
    sensor: SensorModel,
    rng: np.random.Generator,
    z_offset: float,
    window: tuple[float, float],
    dead: BoolMask | None = None,
    resolution: float = 0.05,
) -> Sightings:
    """Sample a true track through the sensor model.

    Every random draw is made for every candidate sample in a fixed order, so results depend
    only on the generator's state and the inputs (deterministic for a seed).

    Parameters
    ----------
    track : Track
        True positions (metres, project frame).
    sensor : SensorModel
        Sensor parameters.
    rng : numpy.random.Generator
        Source of randomness (seeded by the caller, one stream per person and day).
    z_offset : float
        This person's tag height offset (metres).
    window : (float, float)
        Only sightings within ``[t0, t1)`` are produced.
    dead : ndarray of bool, optional
        Dead-spot raster (image orientation, ``resolution`` m/px); True = no sighting there.
    """
    empty = np.zeros(0)
    if len(track.t) == 0:
        return Sightings(empty, empty, empty, empty, np.zeros(0, bool), np.zeros(0, bool))
    t_lo = max(float(track.piece_start.min()), window[0])
    t_hi = min(float(track.piece_end.max()), window[1])
    period = 1.0 / sensor.rate_hz
    n = (
        int(max(t_hi - t_lo, 0.0) * sensor.rate_hz * (1.0 + sensor.jitter) / (1.0 - sensor.jitter))
        + 2
    )
    steps = period * (1.0 + rng.uniform(-sensor.jitter, sensor.jitter, n))
    ts = t_lo + rng.uniform(0.0, period) + np.cumsum(steps) - steps[0]
    err = rng.standard_normal((n, 2)) * sensor.sigma_m
    is_out = rng.random(n) < sensor.outlier_rate
    out_ang = rng.uniform(0.0, 2.0 * np.pi, n)
    out_dist = rng.uniform(sensor.outlier_min_m, sensor.outlier_max_m, n)
    z_noise = rng.standard_normal(n) * sensor.z_noise_sd_m
    span_h = max(t_hi - t_lo, 0.0) / 3600.0
    n_gaps = int(rng.poisson(sensor.gap_rate_per_hour * span_h))
    gap_t0 = rng.uniform(t_lo, max(t_hi, t_lo), n_gaps)
    gap_len = np.clip(rng.exponential(sensor.gap_mean_s, n_gaps), 1.0, sensor.gap_max_s)

    keep = ts < t_hi
    p = np.searchsorted(track.piece_start, ts, side="right") - 1
    keep &= p >= 0
    keep &= ts <= track.piece_end[np.clip(p, 0, None)]
    if n_gaps:
        order = np.argsort(gap_t0, kind="stable")
        g0, g1 = gap_t0[order], gap_t0[order] + gap_len[order]
        g1 = np.maximum.accumulate(g1)
        k = np.searchsorted(g0, ts, side="right") - 1
        in_gap = (k >= 0) & (ts < g1[np.clip(k, 0, None)])
        keep &= ~in_gap
    xt = np.interp(ts, track.t, track.x)
    yt = np.interp(ts, track.t, track.y)
    vi = np.clip(np.searchsorted(track.t, ts, side="right") - 1, 0, len(track.t) - 1)
    seated = track.seated[vi]
    if dead is not None:
        rows_total, cols_total = dead.shape
        cols = np.floor(xt / resolution).astype(np.int64)
        rows = rows_total - 1 - np.floor(yt / resolution).astype(np.int64)
        inside = (rows >= 0) & (rows < rows_total) & (cols >= 0) & (cols < cols_total)
        hit = np.zeros(n, dtype=bool)
        hit[inside] = dead[rows[inside], cols[inside]]
        keep &= ~hit
    x = xt + err[:, 0] + np.where(is_out, out_dist * np.cos(out_ang), 0.0)
    y = yt + err[:, 1] + np.where(is_out, out_dist * np.sin(out_ang), 0.0)
    z = np.where(seated, sensor.z_seated_m + 0.5 * z_offset, sensor.z_standing_m + z_offset)
    z = z + z_noise + np.where(is_out, 0.2 * err[:, 0] / max(sensor.sigma_m, 1e-9), 0.0)
    return Sightings(ts[keep], x[keep], y[keep], z[keep], is_out[keep], seated[keep])


def dead_zones(
    free: BoolMask,
    resolution: float,
    *,
    sensor: SensorModel,
    rng: np.random.Generator,
    doors: list[tuple[float, float]] | None = None,
) -> BoolMask:
    """Dead-spot raster: patches near walls/obstacles and disks on some doorways.

    A smooth random field (white noise blurred over ~1 m) selects ``wall_dead_fraction`` of the
    free pixels within ``wall_dead_m`` of a non-free pixel; ``doorway_dead_fraction`` of the
    given doorway centres get a dead disk of ``doorway_dead_radius_m``.
    """
    rows, cols = free.shape
    dead = np.zeros_like(free, dtype=bool)
    noise = rng.standard_normal((rows // 10 + 2, cols // 10 + 2))
    if sensor.wall_dead_fraction > 0 and sensor.wall_dead_m > 0:
        near = free & (ndi.distance_transform_edt(free) * resolution < sensor.wall_dead_m)
        smooth = ndi.gaussian_filter(noise, sigma=max(1.0 / (resolution * 10), 1.0))
        field = np.kron(smooth, np.ones((10, 10)))[:rows, :cols]
        if near.any():
            cut = np.quantile(field[near], 1.0 - sensor.wall_dead_fraction)
            dead |= near & (field > cut)
    doors = doors or []
    k = int(round(sensor.doorway_dead_fraction * len(doors)))
    # a random rank per place, not a draw among the doors: closing one door of a plan leaves
    # the dead doorways among the others as they were
    rank = rng.random(noise.shape)
    if k and sensor.doorway_dead_radius_m > 0:
        px = [(rows - 1 - int(y / resolution), int(x / resolution)) for x, y in doors]
        at = [rank[min(max(r, 0), rows - 1) // 10, min(max(c, 0), cols - 1) // 10]
              for r, c in px]
        pick = np.sort(np.lexsort((np.arange(len(doors)), np.asarray(at)))[:k])
        r_px = int(round(sensor.doorway_dead_radius_m / resolution))
        stamp = np.zeros_like(dead)
        for i in pick:
            r, c = px[int(i)]
            if 0 <= r < rows and 0 <= c < cols:
                stamp[r, c] = True
        dead |= ndi.binary_dilation(stamp, structure=disk(r_px)) & free
    return np.asarray(dead)
