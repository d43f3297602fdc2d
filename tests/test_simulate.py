"""Tests of the office simulator (JuPedSim) and its Bat-like sensor model."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy import ndimage as ndi
from typer.testing import CliRunner

from conftest import shared_path
from test_drift_scenario import office  # the scenario building: corridor, rooms A and B
from treadmap.cli import app
from treadmap.errors import InputError
from treadmap.floorplan import FloorPlan, load_plan, read_grey
from treadmap.simulate import Routine, SensorModel, run, simulate, write_sightings
from treadmap.simulate.geometry import build_walkable, rooms_from_free, rooms_from_truth
from treadmap.simulate.sensor import Track, dead_zones, observe

PLAN = "Freiburg52_scan"


def _still(t1: float, *, seated: bool, xy: tuple[float, float] = (5.0, 5.0)) -> Track:
    return Track(
        t=np.array([0.0, t1]),
        x=np.array([xy[0], xy[0]]),
        y=np.array([xy[1], xy[1]]),
        seated=np.array([seated, seated]),
        piece_start=np.array([0.0]),
        piece_end=np.array([t1]),
    )


# ----------------------------------------------------------------------------- sensor model
def test_sensor_error_rate_and_height_statistics() -> None:
    sensor = SensorModel(gap_rate_per_hour=0.0)
    obs = observe(
        _still(20000.0, seated=False),
        sensor=sensor,
        rng=np.random.default_rng(3),
        z_offset=0.0,
        window=(0.0, 20000.0),
    )
    good = ~obs.outlier
    err = np.hypot(obs.x[good] - 5.0, obs.y[good] - 5.0)
    assert np.quantile(err, 0.95) == pytest.approx(0.03, abs=0.002)
    rate = len(obs.t) / 20000.0
    assert rate == pytest.approx(1.0, abs=0.02)
    gaps = np.diff(obs.t)
    assert gaps.min() >= 0.8 - 1e-9 and gaps.max() <= 1.2 + 1e-9  # ±20 % jitter
    assert np.median(gaps) == pytest.approx(1.0, abs=0.02)
    assert np.mean(obs.z[good]) == pytest.approx(1.2, abs=0.005)
    assert np.std(obs.z[good]) == pytest.approx(0.015, abs=0.003)
    # rare reflections, metres off
    share = obs.outlier.mean()
    assert 0.0005 < share < 0.005
    off = np.hypot(obs.x[obs.outlier] - 5.0, obs.y[obs.outlier] - 5.0)
    assert off.min() > 0.9 and off.max() < 5.2


def test_sensor_seated_height() -> None:
    obs = observe(
        _still(3600.0, seated=True),
        sensor=SensorModel(),
        rng=np.random.default_rng(1),
        z_offset=0.0,
        window=(0.0, 3600.0),
    )
    assert np.median(obs.z) == pytest.approx(0.85, abs=0.01)
    assert obs.seated.all()


def test_sensor_obstruction_gaps_last_seconds() -> None:
    sensor = SensorModel(gap_rate_per_hour=60.0, gap_mean_s=5.0, outlier_rate=0.0)
    obs = observe(
        _still(3600.0, seated=False),
        sensor=sensor,
        rng=np.random.default_rng(2),
        z_offset=0.0,
        window=(0.0, 3600.0),
    )
    gaps = np.diff(obs.t)
    long = gaps[gaps > 1.5]
    assert 20 <= len(long) <= 90  # ~60 gaps per hour, some merge or fall between samples
    assert long.max() < 45.0  # gaps are at most 20 s; two may overlap
    assert len(obs.t) < 3600 * 0.97


def test_sensor_window_and_breaks() -> None:
    track = Track(
        t=np.array([0.0, 100.0, 200.0, 300.0]),
        x=np.array([1.0, 1.0, 9.0, 9.0]),
        y=np.array([1.0, 1.0, 1.0, 1.0]),
        seated=np.zeros(4, bool),
        piece_start=np.array([0.0, 200.0]),
        piece_end=np.array([100.0, 300.0]),
    )
    obs = observe(
        track,
        sensor=SensorModel(outlier_rate=0.0, gap_rate_per_hour=0.0),
        rng=np.random.default_rng(0),
        z_offset=0.0,
        window=(50.0, 250.0),
    )
    assert obs.t.min() >= 50.0 and obs.t.max() < 250.0
    assert not ((obs.t > 100.0) & (obs.t < 200.0)).any()  # nothing seen during a break
    assert np.all(np.abs(obs.x - np.where(obs.t <= 100, 1.0, 9.0)) < 0.1)


def test_dead_zones_suppress_sightings() -> None:
    free = np.ones((100, 200), dtype=bool)
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = False
    sensor = SensorModel(
        wall_dead_fraction=0.0, doorway_dead_fraction=1.0, doorway_dead_radius_m=1.0
    )
    dead = dead_zones(free, 0.05, sensor=sensor, rng=np.random.default_rng(0), doors=[(5.0, 2.5)])
    assert dead.sum() * 0.05**2 == pytest.approx(math.pi, rel=0.05)
    walk = Track(
        t=np.array([0.0, 8.0]),
        x=np.array([1.0, 9.0]),
        y=np.array([2.5, 2.5]),
        seated=np.zeros(2, bool),
        piece_start=np.array([0.0]),
        piece_end=np.array([8.0]),
    )
    obs = observe(
        walk,
        sensor=SensorModel(outlier_rate=0.0, gap_rate_per_hour=0.0, rate_hz=10.0),
        rng=np.random.default_rng(0),
        z_offset=0.0,
        window=(0.0, 8.0),
        dead=dead,
        resolution=0.05,
    )
    assert len(obs.t) > 40
    assert not (np.abs(obs.x - 5.0) < 0.95).any()
    walls = dead_zones(
        free,
        0.05,
        sensor=SensorModel(wall_dead_fraction=0.5, wall_dead_m=0.3),
        rng=np.random.default_rng(0),
    )
    dist = ndi.distance_transform_edt(free) * 0.05
    assert walls.any() and (dist[walls] < 0.3).all()


def test_sensor_validation() -> None:
    with pytest.raises(ValueError, match="jitter"):
        SensorModel(jitter=1.5).validate()


# ----------------------------------------------------------------------------- geometry
def _two_rooms(door_px: int) -> np.ndarray:
    free = np.zeros((100, 202), dtype=bool)
    free[2:98, 2:100] = True
    free[2:98, 102:200] = True
    free[50 - door_px // 2 : 50 - door_px // 2 + door_px, 100:102] = True
    return free


def test_walkable_keeps_doorways_open_and_closes_slots() -> None:
    wide = build_walkable(_two_rooms(18), 0.05, clearance_m=0.2, passage_m=0.3)  # 0.9 m door
    assert wide.polygon.geom_type == "Polygon" and wide.polygon.is_valid
    assert wide.polygon.contains(shapely_point(2.0, 2.5)) and wide.polygon.contains(
        shapely_point(8.0, 2.5)
    )
    narrow = build_walkable(_two_rooms(10), 0.05, clearance_m=0.2, passage_m=0.3)  # 0.5 m slot
    assert not (
        narrow.polygon.contains(shapely_point(2.0, 2.5))
        and narrow.polygon.contains(shapely_point(8.0, 2.5))
    )
    # eroded by the body clearance
    assert wide.polygon.area == pytest.approx(2 * (4.9 - 0.4) * (4.8 - 0.4), rel=0.03)


def shapely_point(x: float, y: float):  # noqa: ANN201 - tiny helper
    import shapely

    return shapely.Point(x, y)


def test_rooms_from_truth_and_from_free() -> None:
    plan = _two_rooms(18)
    truth = plan.copy()
    truth[:, 100:102] = False  # the GT separator line across the doorway
    rooms = rooms_from_truth(truth, plan, 0.05)
    assert len([i for i in np.unique(rooms.labels) if i > 0]) == 2
    assert len(rooms.doors) == 1
    x, y, a, b = rooms.doors[0]
    assert x == pytest.approx(5.05, abs=0.05) and y == pytest.approx(2.5, abs=0.1) and a != b
    auto = rooms_from_free(plan, 0.05)
    assert len([i for i in np.unique(auto.labels) if i > 0]) == 2 and len(auto.doors) == 1
    with pytest.raises(InputError, match="px"):
        rooms_from_truth(truth[:50], plan, 0.05)


# ----------------------------------------------------------------------------- whole simulator
@pytest.fixture(scope="module")
def small_run():
    plan = load_plan(shared_path("floorplans", "ipa", f"{PLAN}_furnitures.png"))
    truth = read_grey(shared_path("floorplans", "ipa", f"{PLAN}_gt_segmentation.png"))
    res = run(plan, truth=truth, people=4, hours=0.5, seed=7)
    return plan, truth, res


def test_simulation_is_deterministic(small_run, tmp_path) -> None:
    plan, truth, res = small_run
    again = simulate(plan, truth=truth, people=4, hours=0.5, seed=7)
    for name in ("a.parquet", "b.parquet"):
        write_sightings(res.table if name == "a.parquet" else again, tmp_path / name)
    assert (tmp_path / "a.parquet").read_bytes() == (tmp_path / "b.parquet").read_bytes()
    write_sightings(res.table, tmp_path / "a.csv")
    write_sightings(again, tmp_path / "b.csv")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    other = simulate(plan, truth=truth, people=4, hours=0.5, seed=8)
    assert not other.equals(res.table)


def test_site_seed_keeps_the_staff_and_the_building_across_days(small_run) -> None:
    plan, truth, res = small_run  # seed 7
    day2 = run(plan, truth=truth, people=4, hours=0.5, seed=8, site_seed=7)
    assert day2.layout.places == res.layout.places  # desks, visit points, entrance
    assert day2.layout.desks == res.layout.desks
    assert not day2.table.equals(res.table)  # another day: other walks, other sightings
    other = run(plan, truth=truth, people=4, hours=0.5, seed=8)  # site seed = seed = 8
    assert other.layout.places != res.layout.places


def test_site_seed_keeps_the_staff_when_a_door_is_closed() -> None:
    """Closing a door between two rooms (both still reachable) leaves the staff where it was:
    desks, meeting seats and visit points stay, but for a few in the rooms beside the door
    (its wall is now whole, so the space near the wall changed there), and the dead spots
    away from the door stay. It reshuffled every place before."""
    before = run(office(door_ab=True, table=None), truth=None, people=20, hours=0.2,
                 seed=1, site_seed=5)
    after = run(office(door_ab=False, table=None), truth=None, people=20, hours=0.2,
                seed=2, site_seed=5)
    same = [p == q for p, q in zip(before.layout.places, after.layout.places, strict=True)]
    assert sum(same) >= 0.75 * len(same)
    assert all(s for s, p in zip(same, before.layout.places, strict=True) if p[1] < 2.2)
    sensor = SensorModel(doorway_dead_fraction=0.5)
    dead = [dead_zones(office(door_ab=d, table=None).free, 0.05, sensor=sensor,
                       rng=np.random.default_rng([5, 2]), doors=doors)
            for d, doors in ((True, [(7.1, 5.5), (3.5, 2.3), (10.5, 2.3)]),
                             (False, [(3.5, 2.3), (10.5, 2.3)]))]
    away = np.ones(dead[0].shape, dtype=bool)
    away[48:76, 130:158] = False  # within 0.7 m of the closed door
    assert (dead[0] & away).any()
    assert np.array_equal(dead[0] & away, dead[1] & away)


def test_desks_visit_points_and_seats_are_picked_independently() -> None:
    """Each kind of place has its own random order: a visit point or a meeting seat is not
    a desk again, and desks that fit 1 m apart are distinct (one shared order put the first
    visit point of a room on a desk, and a room's extra desks on the first ones)."""
    lay = run(office(door_ab=True, table=None), truth=None, people=20, hours=0.2,
              seed=1, site_seed=5).layout
    desks = {lay.places[d] for d in lay.desks}
    assert len(desks) == len(lay.desks)
    visits = {lay.places[v] for vs in lay.visit_points.values() for v in vs}
    seats = {lay.places[v] for vs in lay.meeting_seats.values() for v in vs}
    assert not desks & visits
    assert not desks & seats


def test_simulation_contract_and_sensor(small_run) -> None:
    _, _, res = small_run
    t = res.table
    assert t.column_names == ["person", "t", "x", "y", "z"]
    assert str(t.schema.field("t").type) == "timestamp[us, tz=UTC]"
    df = t.to_pandas()
    assert df.person.nunique() == 4
    assert (df.groupby("person").t.apply(lambda s: s.is_monotonic_increasing)).all()
    # about one sighting per second per present person
    span = df.groupby("person").t.agg(lambda s: (s.max() - s.min()).total_seconds())
    rate = df.groupby("person").size() / span
    assert ((rate > 0.6) & (rate < 1.05)).all()
    z = df.z.to_numpy()
    good = ~res.outlier
    assert np.median(z[res.seated & good]) == pytest.approx(0.85, abs=0.05)
    assert np.median(z[~res.seated & good]) == pytest.approx(1.2, abs=0.05)
    assert 0 < res.outlier.sum() < 0.01 * len(z)
    assert res.stats["stuck"] <= 1


def test_people_stay_in_free_space_and_visit_rooms(small_run) -> None:
    plan, truth, res = small_run
    df = res.table.to_pandas()
    good = ~res.outlier
    rows, cols = plan.to_pixel(df.x.to_numpy()[good], df.y.to_numpy()[good])
    inside = (rows >= 0) & (rows < plan.shape[0]) & (cols >= 0) & (cols < plan.shape[1])
    free = ndi.binary_dilation(plan.free, iterations=1)
    assert inside.all()
    assert free[rows, cols].mean() > 0.999
    labels, _ = ndi.label(truth >= 250)
    counts = np.bincount(labels[rows, cols])
    assert (counts[1:] >= 20).sum() >= 4  # desks, colleagues, meeting room, corridor
    # walking speed between consecutive standing sightings
    p = df.person.to_numpy()
    tt = df.t.astype("int64").to_numpy() / 1e6
    x, y = df.x.to_numpy(), df.y.to_numpy()
    same = (p[1:] == p[:-1]) & good[1:] & good[:-1] & ~res.seated[1:] & ~res.seated[:-1]
    v = np.hypot(np.diff(x), np.diff(y))[same] / np.diff(tt)[same]
    moving = v[v > 0.3]
    assert len(moving) > 100
    assert 0.9 < np.median(moving) < 1.45


def test_closing_a_room_keeps_people_out(small_run) -> None:
    """Scenario hook: wall up the doorway of a room in the plan; nobody is seen inside it."""
    plan, truth, _ = small_run
    tfree = truth >= 250
    rooms = rooms_from_truth(tfree, plan.free, plan.resolution)
    single = [
        i for i in range(1, int(rooms.labels.max()) + 1) if rooms.degree(i) == 1 and i != rooms.hub
    ]
    room = max(single, key=lambda i: rooms.area_m2[i])
    door = next(d for d in rooms.doors if room in (d[2], d[3]))
    sep, _ = ndi.label(plan.free & ~tfree, structure=np.ones((3, 3)))
    r, c = plan.to_pixel(door[0], door[1])
    near = sep[max(int(r) - 3, 0) : int(r) + 4, max(int(c) - 3, 0) : int(c) + 4]
    line = sep == np.bincount(near[near > 0]).argmax()
    closed = plan.free & ~ndi.binary_dilation(line, iterations=2)
    res = run(
        FloorPlan(closed, plan.resolution, "closed"), truth=truth, people=4, hours=0.3, seed=3
    )
    df = res.table.to_pandas()
    good = ~res.outlier
    rr, cc = plan.to_pixel(df.x.to_numpy()[good], df.y.to_numpy()[good])
    assert len(rr) > 1000
    assert not (rooms.labels[rr, cc] == room).any()


def test_no_truth_uses_derived_rooms(small_run) -> None:
    plan, _, _ = small_run
    res = run(plan, truth=None, people=2, hours=0.2, seed=1)
    assert res.rooms.source == "free"
    assert res.table.num_rows > 500


def test_bad_options() -> None:
    plan = FloorPlan(np.ones((50, 50), bool))
    with pytest.raises(InputError, match="people"):
        run(plan, people=0, hours=1, seed=0)
    with pytest.raises(InputError, match="hours"):
        run(plan, people=1, hours=0, seed=0)
    with pytest.raises(InputError, match="walkable"):
        run(FloorPlan(np.zeros((50, 50), bool)), people=1, hours=1, seed=0)


def test_cli_simulate_writes_contract_and_sidecar(tmp_path) -> None:
    plan = shared_path("floorplans", "ipa", f"{PLAN}_furnitures.png")
    truth = shared_path("floorplans", "ipa", f"{PLAN}_gt_segmentation.png")
    out = tmp_path / "sim.parquet"
    args = [
        "simulate",
        "--floorplan",
        str(plan),
        "--truth",
        str(truth),
        "--people",
        "2",
        "--hours",
        "0.2",
        "--seed",
        "5",
        "--out",
        str(out),
        "--sensor-error",
        "0.05",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    table = pq.read_table(out)
    assert table.num_rows > 300 and set(table.column_names) >= {"person", "t", "x", "y", "z"}
    meta = json.loads((tmp_path / "sim.parquet.json").read_text())
    assert meta["seed"] == 5 and meta["people"] == 2 and meta["hours"] == 0.2
    assert meta["sensor"]["error_r95_m"] == 0.05 and meta["routine"]["model"] == "cfsm"
    assert meta["jupedsim_version"] and meta["plan_sha256"]
    first = out.read_bytes()
    assert CliRunner().invoke(app, args).exit_code == 0
    assert out.read_bytes() == first
    bad = CliRunner().invoke(app, [*args[:-4], "--out", str(tmp_path / "x.txt")])
    assert bad.exit_code != 0


def test_routine_model_choice_is_validated(small_run) -> None:
    plan, truth, _ = small_run
    with pytest.raises(InputError, match="model"):
        run(plan, truth=truth, people=1, hours=0.1, seed=0, routine=Routine(model="nope"))
