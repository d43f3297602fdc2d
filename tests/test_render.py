"""Figures of the linkage stage (paper Fig. 4, 6, 8) and ``treadmap render``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image
from typer.testing import CliRunner

from treadmap import linkage, render
from treadmap.cli import app
from treadmap.model import DIR_E, Grid

runner = CliRunner()


def _office(n_persons: int = 3, seconds: int = 600) -> pa.Table:
    """Two desks and a corridor: people sit (jitter) and walk between them at 1.2 m/s."""
    rng = np.random.default_rng(11)
    persons, ts, xs, ys = [], [], [], []
    for p in range(n_persons):
        desk = np.array([1.0 + p, 1.0])
        other = np.array([6.0, 3.0])
        for t in range(seconds):
            phase = (t // 100) % 2
            f = min(1.0, (t % 100) * 1.2 / 6.0)
            a, b = (desk, other) if phase == 0 else (other, desk)
            pos = a + (b - a) * f if (t % 100) > 20 else a
            persons.append(f"p{p}")
            ts.append(float(t))
            xs.append(float(pos[0] + rng.normal(0, 0.05)))
            ys.append(float(pos[1] + rng.normal(0, 0.05)))
    return pa.table({"person": persons, "t": ts, "x": xs, "y": ys,
                     "z": pa.array([1.1] * len(ts), pa.float64())})


def test_raster_and_link_geometry() -> None:
    ld = linkage.votes_of_table(_office(), grid=Grid(0.3, -0.5, 0.2), lt=5, ll=0.4, keep=0.6)
    raster, (x0, x1, y0, y1) = render.occupancy_raster(ld, pad=2)
    assert raster.sum() == ld.sightings.sum() == 1800
    assert (x1 - x0) / 0.3 == raster.shape[1] or np.isclose((x1 - x0) / 0.3, raster.shape[1])
    # the busiest raster cell is the busiest occupancy cell, at the right metric place
    k = int(np.argmax(ld.sightings))
    r, c = np.unravel_index(int(np.argmax(raster)), raster.shape)
    assert np.isclose(x0 + (c + 0.5) * 0.3, ld.grid.centre(ld.cell_ix[k], ld.cell_iy[k])[0])
    assert np.isclose(y0 + (r + 0.5) * 0.3, ld.grid.centre(ld.cell_ix[k], ld.cell_iy[k])[1])
    segs = render._link_segments(ld)
    assert segs.shape == (int(ld.linked.sum()), 2, 2)
    lengths = np.hypot(*(segs[:, 1] - segs[:, 0]).T)
    assert np.allclose(lengths, 0.3)  # every link joins two neighbouring cell centres
    first = np.flatnonzero(ld.linked)[0]
    cx, cy = ld.grid.centre(ld.ix[first], ld.iy[first])
    assert np.allclose(segs[0, 0], (cx, cy))
    east = ld.dir[first] == DIR_E
    assert np.allclose(segs[0, 1], (cx + 0.3 * east, cy + 0.3 * (not east)))


def test_render_writes_deterministic_pngs(tmp_path: Path) -> None:
    table = _office()
    ld = linkage.votes_of_table(table, grid=Grid(0.3), lt=5, ll=0.4, keep=0.6)
    curve = linkage.sweep_max_vote(table, [0.0, 0.1, 0.2, 0.4, 0.6], grid=Grid(0.3), lt=5)
    assert curve[0][1] > curve[-1][1]
    settle = linkage.settle_ll(curve)
    a = render.render(ld, tmp_path / "a", curve=curve, settle=settle, lt=5)
    b = render.render(ld, tmp_path / "b", curve=curve, settle=settle, lt=5)
    assert [p.name for p in a] == ["fig4a_occupancy_linear.png", "fig4b_occupancy_log.png",
                                   "fig6_max_vote_vs_ll.png", "fig8_linkage_diagram.png"]
    for pa_, pb in zip(a, b, strict=True):
        assert pa_.read_bytes() == pb.read_bytes()
        img = Image.open(pa_)
        assert img.size[0] > 300 and img.size[1] > 200
        arr = np.asarray(img.convert("L"))
        assert arr.min() < 100 and arr.max() > 200  # something drawn on a light background


def test_render_cli_input_and_archive(tmp_path: Path) -> None:
    src = tmp_path / "s.parquet"
    table = _office()
    pq.write_table(table, src)
    res = runner.invoke(app, ["render", "--input", str(src), "--out", str(tmp_path / "f"),
                              "--lls", "0,0.2,0.4"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    # by default the topology stage's Figures 9-12 come too, and the rooms and doorways the
    # four cell phases agree on (what refresh stores)
    assert sorted(p.name for p in (tmp_path / "f").glob("*.png")) == [
        "fig09_skeleton.png", "fig10_backbone.png", "fig11_consensus.png", "fig11_regions.png",
        "fig12_objects.png",
        "fig4a_occupancy_linear.png", "fig4b_occupancy_log.png", "fig6_max_vote_vs_ll.png",
        "fig8_linkage_diagram.png"]
    # the archive's current epoch: one day file in the archive layout, votes computed on the fly
    state = tmp_path / "state"
    day = state / "archive" / "day=2026-01-05" / "sightings.parquet"
    day.parent.mkdir(parents=True)
    prepared = linkage.prepare_sightings(table)
    t = pa.array(prepared.column("t_us").to_numpy() + 1_767_571_200_000_000,
                 pa.timestamp("us", tz="UTC"))
    pq.write_table(pa.table({"person": prepared.column("person"), "t": t,
                             "x": prepared.column("x"), "y": prepared.column("y"),
                             "z": prepared.column("z"),
                             "floor": pa.nulls(prepared.num_rows, pa.string())}), day)
    res = runner.invoke(app, ["--state", str(state), "render", "--out", str(tmp_path / "g"),
                              "--lls", "", "--no-topology"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "2026-01-05..2026-01-05" in res.output
    assert sorted(p.name for p in (tmp_path / "g").glob("*.png")) == [
        "fig4a_occupancy_linear.png", "fig4b_occupancy_log.png", "fig8_linkage_diagram.png"]
    # the same figure from --input and from the archive: same diagram, same Fig. 8 bytes
    assert (tmp_path / "f" / "fig8_linkage_diagram.png").read_bytes() == (
        tmp_path / "g" / "fig8_linkage_diagram.png").read_bytes()


def test_topology_hook_adds_figures_9_to_12(tmp_path: Path) -> None:
    from treadmap.topology import analyse_diagram

    ld = linkage.votes_of_table(_office(), grid=Grid(0.3), lt=5, ll=0.4, keep=0.6)
    paths = render.render(ld, tmp_path, topology=analyse_diagram(ld))
    names = [p.name for p in paths]
    assert names[:3] == ["fig4a_occupancy_linear.png", "fig4b_occupancy_log.png",
                         "fig8_linkage_diagram.png"]
    extra = names[3:]
    assert extra and all(p.exists() for p in paths)
    assert any("fig09" in n or "fig9" in n for n in extra)


def test_render_input_draws_the_nightly_diagram_not_raw_votes(tmp_path: Path) -> None:
    """``render --input`` applies the ingest rules and per-day votes, as ``refresh`` does.

    Reflections (a sighting 3 m off and straight back) link through walls in raw votes; the
    ingest rules drop them, so ``render --input FILE`` must draw what ``ingest FILE`` then
    ``render`` draws from the archive, not the raw votes of ``treadmap votes``.
    """
    table = _office(seconds=900)
    t0 = 1_767_571_200.0  # 2026-01-05 00:00 UTC
    x = np.asarray(table.column("x")).copy()
    y = np.asarray(table.column("y")).copy()
    spikes = np.arange(30, table.num_rows, 37)
    y[spikes] += 3.0  # out and back between two sightings one second apart
    x[spikes] += 1.5
    noisy = table.set_column(1, "t", pa.array(np.asarray(table.column("t")) + t0))
    noisy = noisy.set_column(2, "x", pa.array(x)).set_column(3, "y", pa.array(y))
    src = tmp_path / "noisy.parquet"
    pq.write_table(noisy, src)
    res = runner.invoke(app, ["--state", str(tmp_path / "unused"), "render", "--input", str(src),
                              "--out", str(tmp_path / "f"), "--lls", "", "--no-topology"],
                        catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "reflection_spike" in res.output
    assert not (tmp_path / "unused").exists()  # a scratch state, nothing stored
    state = tmp_path / "state"
    res = runner.invoke(app, ["--state", str(state), "ingest", str(src)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["--state", str(state), "render", "--out", str(tmp_path / "g"),
                              "--lls", "", "--no-topology"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    fig = "fig8_linkage_diagram.png"
    assert (tmp_path / "f" / fig).read_bytes() == (tmp_path / "g" / fig).read_bytes()
    raw = linkage.votes_of_table(noisy, grid=Grid(0.3), lt=5, ll=0.4, keep=0.6)
    render.render(raw, tmp_path / "raw")
    assert (tmp_path / "raw" / fig).read_bytes() != (tmp_path / "f" / fig).read_bytes()
