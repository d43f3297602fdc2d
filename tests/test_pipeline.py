"""The nightly job: daily votes computed once per day, late data recomputes one day only."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from treadmap import pipeline
from treadmap.config import load_settings
from treadmap.ingest import day_file, ingest_paths


def _walk(person: str, day: str, hour: int, n: int = 120) -> str:
    # a person walking along x at 1 m/s, sighted once a second
    return "".join(
        f"{person},{day}T{hour:02d}:{i // 60:02d}:{i % 60:02d}Z,"
        f"{i * 1.0:.1f},{1.0 + (i % 3) * 0.05:.2f}\n"
        for i in range(n)
    )


@pytest.fixture
def settings(tmp_path: Path):
    return load_settings(None, env={}, state=tmp_path / "state")


def test_daily_votes_once_per_day_and_late_data_recomputes_that_day(
    settings, tmp_path: Path
) -> None:
    a = tmp_path / "a.csv"
    a.write_text("person,t,x,y\n" + _walk("p", "2026-03-02", 9) + _walk("q", "2026-03-03", 9))
    ingest_paths(settings, [a])
    done, sightings, problems = pipeline.compute_daily_votes(settings)
    assert done == ["2026-03-02", "2026-03-03"] and sightings == 240 and not problems
    assert pipeline.compute_daily_votes(settings)[0] == []
    time.sleep(0.01)
    late = tmp_path / "late.csv"
    late.write_text("person,t,x,y\n" + _walk("r", "2026-03-02", 11))
    ingest_paths(settings, [late])
    done, sightings, _ = pipeline.compute_daily_votes(settings)
    assert done == ["2026-03-02"] and sightings == 240


def test_changed_linkage_parameters_recompute_every_day(settings, tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text("person,t,x,y\n" + _walk("p", "2026-03-02", 9))
    ingest_paths(settings, [a])
    pipeline.compute_daily_votes(settings)
    settings.linkage.ll = 0.5
    assert pipeline.compute_daily_votes(settings)[0] == ["2026-03-02"]


def test_corrupt_day_file_is_reported_and_other_days_processed(settings, tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text("person,t,x,y\n" + _walk("p", "2026-03-02", 9) + _walk("q", "2026-03-03", 9))
    ingest_paths(settings, [a])
    bad = day_file(settings.state, "2026-03-03")
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])  # truncated
    done, _, problems = pipeline.compute_daily_votes(settings)
    assert done == ["2026-03-02"]
    assert len(problems) == 1 and "2026-03-03" in problems[0]


def test_epoch_window() -> None:
    days = ["2026-01-01", "2026-01-10", "2026-01-27", "2026-01-28"]
    assert pipeline.epoch_window(days, until=None, epoch_days=27) == days[1:]
    assert pipeline.epoch_window(days, until="2026-01-27", epoch_days=27) == days[:3]
    assert pipeline.epoch_window([], until=None, epoch_days=27) == []


@pytest.fixture(scope="module")
def demo_sightings(tmp_path_factory):
    import pyarrow.parquet as pq

    from treadmap import simulate
    from treadmap.demo import demo_building, truth_png

    building = demo_building()
    table = simulate.simulate(
        building.furnished, truth=truth_png(building), people=6, hours=2.0, days=2, seed=11
    )
    path = tmp_path_factory.mktemp("demo") / "sightings.parquet"
    pq.write_table(table, path)
    return path


def test_refresh_end_to_end_is_deterministic(demo_sightings, tmp_path: Path) -> None:
    from treadmap import state

    texts = []
    for k in range(2):
        s = load_settings(None, env={}, state=tmp_path / f"s{k}")
        ingest_paths(s, [demo_sightings])
        result = pipeline.refresh(s, publish=False)
        assert result.epoch == "2026-01-05..2026-01-06"
        assert result.counts["regions"] >= 1 and result.sightings > 1000
        topo = pipeline.load_topology(s)
        # the demo's sensor is Bat-class: 3 cm r95, 1.2 cm per axis
        assert 0.005 < topo.meta["position_noise_m"] < 0.03
        texts.append(state.topology_json(topo))
        again = pipeline.refresh(s, publish=False)
        assert again.days_processed == [] and again.digest == result.digest
    assert texts[0] == texts[1]


def test_refresh_until_and_window(demo_sightings, tmp_path: Path) -> None:
    s = load_settings(None, env={}, state=tmp_path / "s")
    ingest_paths(s, [demo_sightings])
    one = pipeline.refresh(s, publish=False, until="2026-01-05")
    assert one.epoch == "2026-01-05..2026-01-05" and one.days_in_epoch == ["2026-01-05"]
    win = pipeline.refresh(s, publish=False, epoch_days=1)
    assert win.days_in_epoch == ["2026-01-06"]


def test_refresh_without_data_is_a_clear_error(tmp_path: Path) -> None:
    from treadmap.errors import ArchiveError

    s = load_settings(None, env={}, state=tmp_path / "empty")
    with pytest.raises(ArchiveError, match="no sightings archived"):
        pipeline.refresh(s, publish=False)


def _sit_then_walk(person: str, day: str, sd: float, seed: int) -> str:
    # ten minutes seated at (5, 5), then two minutes walking along x at 1 m/s, sighted once a
    # second with Gaussian error of *sd* per axis
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(720):
        x, y = (5.0, 5.0) if i < 600 else (5.0 + (i - 600) * 1.0, 5.0)
        ex, ey = rng.normal(0.0, sd, 2)
        rows.append(f"{person},{day}T09:{i // 60:02d}:{i % 60:02d}Z,{x + ex:.4f},{y + ey:.4f}\n")
    return "".join(rows)


def test_daily_votes_record_the_days_positioning_noise(settings, tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text("person,t,x,y\n" + _sit_then_walk("p", "2026-03-02", 0.1, 1)
                 + _sit_then_walk("q", "2026-03-02", 0.1, 2)
                 + _sit_then_walk("p", "2026-03-03", 0.02, 3))
    ingest_paths(settings, [a])
    pipeline.compute_daily_votes(settings)
    metas = {d: json.loads((pipeline.votes_dir(settings.state, d) / "meta.json").read_text())
             for d in ("2026-03-02", "2026-03-03")}
    # the walk's steady pace adds nothing: the estimate is the sensor's error
    assert metas["2026-03-02"]["noise_m"] == pytest.approx(0.1, rel=0.1)
    assert metas["2026-03-03"]["noise_m"] == pytest.approx(0.02, rel=0.15)
    assert metas["2026-03-02"]["noise_triples"] == 2 * 718
    both = pipeline.window_noise(settings, ["2026-03-02", "2026-03-03"])
    n1, n2 = (metas[d]["noise_triples"] for d in sorted(metas))
    s1, s2 = (metas[d]["noise_m"] for d in sorted(metas))
    assert both == pytest.approx(((s1 ** 2 * n1 + s2 ** 2 * n2) / (n1 + n2)) ** 0.5)
    assert np.isnan(pipeline.window_noise(settings, ["2026-03-09"]))


def test_votes_from_before_the_noise_estimate_are_recomputed_once(settings,
                                                                  tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text("person,t,x,y\n" + _sit_then_walk("p", "2026-03-02", 0.05, 1))
    ingest_paths(settings, [a])
    pipeline.compute_daily_votes(settings)
    meta_path = pipeline.votes_dir(settings.state, "2026-03-02") / "meta.json"
    meta = json.loads(meta_path.read_text())
    old = {k: v for k, v in meta.items() if k not in ("noise_m", "noise_triples")}
    meta_path.write_text(json.dumps(old))
    assert pipeline.compute_daily_votes(settings)[0] == ["2026-03-02"]
    assert json.loads(meta_path.read_text())["noise_m"] == pytest.approx(meta["noise_m"])
    assert pipeline.compute_daily_votes(settings)[0] == []
    # with the raw day retired, the old votes are the record: kept as they are
    meta_path.write_text(json.dumps(old))
    day_file(settings.state, "2026-03-02").unlink()
    assert pipeline.compute_daily_votes(settings)[0] == []


def test_render_diagram_carries_the_noise_refresh_gives_its_topology(settings,
                                                                     tmp_path: Path) -> None:
    from treadmap.cli.linkage import _archive_diagram

    a = tmp_path / "a.csv"
    a.write_text("person,t,x,y\n" + _sit_then_walk("p", "2026-03-02", 0.1, 1)
                 + _sit_then_walk("q", "2026-03-03", 0.05, 2))
    ingest_paths(settings, [a])
    pipeline.compute_daily_votes(settings)
    window = ["2026-03-02", "2026-03-03"]
    nightly = pipeline.window_diagram(settings, window).noise_m
    assert nightly == pytest.approx(pipeline.window_noise(settings, window)) and nightly > 0.05
    assert _archive_diagram(settings)[0][0].noise_m == pytest.approx(nightly)

    def same_as_refresh() -> None:  # render's diagrams at each cell phase are refresh's
        lds = _archive_diagram(settings, phases=settings.linkage.phases)[0]
        assert len(lds) == settings.linkage.phases == 4
        for k, ld in enumerate(lds):
            ref = pipeline.window_diagram(settings, window, k)
            assert ld.grid == ref.grid == settings.linkage.phase_grid(k)
            assert sorted(zip(ld.ix[ld.linked], ld.iy[ld.linked], ld.dir[ld.linked],
                              strict=True)) == \
                sorted(zip(ref.ix[ref.linked], ref.iy[ref.linked], ref.dir[ref.linked],
                           strict=True))
            assert ld.noise_m == pytest.approx(nightly)

    same_as_refresh()
    # with one raw day retired, render reads that day's estimate from its vote metadata
    day_file(settings.state, "2026-03-02").unlink()
    assert _archive_diagram(settings)[0][0].noise_m == pytest.approx(nightly)
    same_as_refresh()


def test_cells_laid_along_a_building_that_lies_askew_in_the_frame(demo_sightings,
                                                                   tmp_path: Path) -> None:
    """A site whose positioning frame is turned by 30° against the building: the walking
    heading says so, and with ``linkage.angle_deg = 30`` (the grid turned about its origin)
    the cells are the unturned site's, so its rooms and doorways are found as there, in the
    positioning frame."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq
    from shapely.affinity import rotate

    from treadmap.linkage import walking_angle

    table = pq.read_table(demo_sightings)
    ox = oy = 30.0  # 100 cells: the turned grid's cells are the unturned grid's
    t = np.radians(30.0)
    dx = table.column("x").to_numpy() - ox
    dy = table.column("y").to_numpy() - oy
    turned = table
    for name, col in (("x", ox + np.cos(t) * dx - np.sin(t) * dy),
                      ("y", oy + np.sin(t) * dx + np.cos(t) * dy)):
        turned = turned.set_column(turned.schema.get_field_index(name), name,
                                   pa.array(col, type=pa.float64()))
    askew = tmp_path / "askew.parquet"
    pq.write_table(turned, askew)
    straight, _ = walking_angle(table, lt=5.0)
    heading, share = walking_angle(turned, lt=5.0)
    assert abs(straight) < 2.0 and abs(heading - 30.0) < 2.0 and share > 0.3

    topos = []
    for name, path, env in (
            ("plain", demo_sightings, {}),
            ("askew", askew, {"TREADMAP_LINKAGE_ANGLE_DEG": "30", "TREADMAP_LINKAGE_ORIGIN_X": "30",
                              "TREADMAP_LINKAGE_ORIGIN_Y": "30"})):
        s = load_settings(None, env=env, state=tmp_path / name)
        ingest_paths(s, [path])
        pipeline.refresh(s, publish=False)
        topos.append(pipeline.load_topology(s))
    plain, askew_topo = topos
    assert askew_topo.meta["grid_angle_deg"] == 30.0
    assert len(askew_topo.regions) == len(plain.regions) >= 3
    assert len(askew_topo.doorways) == len(plain.doorways) >= 2
    for r in askew_topo.regions:  # turned back, each region is one of the plain site's
        back = rotate(r.polygon, -30.0, origin=(ox, oy))
        best = max(back.intersection(p.polygon).area / back.union(p.polygon).area
                   for p in plain.regions)
        assert best > 0.95, (r.id, best)
    # treadmap tune reports the walking heading and the walls' angle, both about 30°
    from typer.testing import CliRunner

    from treadmap.cli import app

    res = CliRunner().invoke(app, ["--state", str(tmp_path / "tune"), "tune", str(askew),
                                   "--lls", "0.2,0.4"], catch_exceptions=False)
    said = " ".join(res.output.split())
    assert res.exit_code == 0, said
    walk = float(said.split("people walk mostly at ")[1].split("°")[0])
    walls = float(said.split("run at about ")[1].split("°")[0])
    assert abs(walk - 30.0) < 2.0 and abs(walls - 30.0) <= 5.0, said
    # left to itself (linkage.auto_angle), the first refresh finds the angle and pins it;
    # the plain site keeps the frame's axes
    from treadmap import alignment

    assert alignment.read_pinned(tmp_path / "plain").angle_deg == 0.0
    s = load_settings(None, env={}, state=tmp_path / "askew-auto")
    ingest_paths(s, [askew])
    result = pipeline.refresh(s, publish=False)
    pinned = alignment.read_pinned(tmp_path / "askew-auto")
    assert abs(pinned.angle_deg - 30.0) < 2.0 and pinned.walls_m > 2 * pinned.axes_m, pinned
    assert any("laid at" in n for n in result.notes), result.notes
    auto = pipeline.load_topology(s)
    assert auto.meta["grid_angle_deg"] == pinned.angle_deg
    # later commands read the pinned angle; a second refresh votes nothing again
    again = load_settings(None, env={}, state=tmp_path / "askew-auto")
    assert again.linkage.angle_deg == pinned.angle_deg
    assert pipeline.refresh(again, publish=False).days_processed == []
    # with auto_angle off the same sightings give other cells (walls as staircases)
    s = load_settings(None, env={"TREADMAP_LINKAGE_AUTO_ANGLE": "false"},
                      state=tmp_path / "askew-axes")
    ingest_paths(s, [askew])
    pipeline.refresh(s, publish=False)
    assert "grid_angle_deg" not in pipeline.load_topology(s).meta
    assert alignment.read_pinned(tmp_path / "askew-axes") is None
