"""Sweeps: file parsing, stable point ids, a real sweep killed midway and resumed, failures, the Dask
path on a real LocalCluster (identical results), reports."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from skinviz.sweep import (
    Sweep,
    SweepError,
    collect_results,
    expand_points,
    load_sweep,
    parse_sweep,
    run_point,
    run_sweep,
)

TINY = """
base = "hand"
set = ["resolution=64"]
outputs = ["height", "normal", "metrics"]
[axes]
"furrows.seed" = {start = 0, stop = 1}
scale = [0.8, 1.2]
"""


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# --- parsing and points ------------------------------------------------------------------------

def test_axes_forms():
    s = parse_sweep({"axes": {"a": [1, 2], "scale": {"start": 0.5, "stop": 1.0, "step": 0.25},
                              "seed": {"start": 0, "stop": 6, "step": 3},
                              "bump": {"linspace": [0.2, 0.8, 4]}, "noise": {"start": 0, "stop": 1, "num": 3}}})
    assert s.axes["a"] == (1, 2)
    assert s.axes["scale"] == (0.5, 0.75, 1.0)  # stop included
    assert s.axes["seed"] == (0, 3, 6) and all(isinstance(v, int) for v in s.axes["seed"])
    assert s.axes["bump"] == (0.2, 0.4, 0.6, 0.8)
    assert s.axes["noise"] == (0.0, 0.5, 1.0)
    s = parse_sweep({"axes": {"scale": {"start": 0.1, "stop": 0.3, "step": 0.1}}})
    assert s.axes["scale"] == (0.1, 0.2, 0.3)  # no 0.30000000000000004, no lost endpoint


@pytest.mark.parametrize("doc,match", [
    ({"axes": {"scale": {"low": 0.5, "high": 1}}}, "needs sampling"),
    ({"axes": {"scale": []}}, "no values"),
    ({"axes": {"scale": {"start": 1, "stop": 0}}}, "empty"),
    ({"outputs": ["picture"]}, "unknown output"),
    ({"outputs": ["render:fancy"]}, "unknown output"),
    ({"sampling": "random"}, "samples"),
    ({"colour": 1}, "unknown keys"),
    ({"metrics": {"thresh": 0.5}}, "unknown \\[metrics\\] options"),
])
def test_bad_sweep_files(doc, match):
    with pytest.raises(SweepError, match=match):
        parse_sweep(doc)


def test_bad_toml(tmp_path):
    with pytest.raises(SweepError, match="not valid TOML"):
        load_sweep(write(tmp_path, "axes = [\n"))
    with pytest.raises(SweepError, match="no such sweep file"):
        load_sweep(tmp_path / "missing.toml")


def test_grid_points_and_stable_ids(tmp_path):
    s = load_sweep(write(tmp_path, TINY))
    pts = expand_points(s)
    assert [p.values for p in pts] == [{"furrows.seed": 0, "scale": 0.8}, {"furrows.seed": 0, "scale": 1.2},
                                       {"furrows.seed": 1, "scale": 0.8}, {"furrows.seed": 1, "scale": 1.2}]
    assert len({p.id for p in pts}) == 4
    assert pts[0].name.startswith("seed=0_scale=0.8--")
    assert pts[0].project["furrows"]["scale"] == 0.8 and pts[0].project["projection"]["resolution"] == 64
    # the id is a function of the resolved parameters, not of their spelling in the file
    s2 = load_sweep(write(tmp_path, TINY.replace('"furrows.seed"', "seed").replace("scale =", "furrows.scale ="),
                          "other.toml"))
    assert [p.id for p in expand_points(s2)] == [p.id for p in pts]
    # ... and changes with any parameter
    s3 = load_sweep(write(tmp_path, TINY.replace("resolution=64", "resolution=80"), "third.toml"))
    assert not {p.id for p in expand_points(s3)} & {p.id for p in pts}


def test_random_sampling_is_seeded():
    doc = {"sampling": "random", "samples": 6, "seed": 7,
           "axes": {"scale": {"low": 0.5, "high": 2.0}, "seed": {"low": 0, "high": 100, "integer": True},
                    "bump": [0.1, 0.2], "noise": {"low": 0.01, "high": 1.0, "log": True}}}
    a = [p.values for p in expand_points(parse_sweep(doc))]
    b = [p.values for p in expand_points(parse_sweep(doc))]
    c = [p.values for p in expand_points(parse_sweep({**doc, "seed": 8}))]
    assert a == b and a != c and len(a) == 6
    assert all(0.5 <= v["scale"] <= 2.0 and isinstance(v["seed"], int) and v["bump"] in (0.1, 0.2)
               and 0.01 <= v["noise"] <= 1.0 for v in a)


def test_invalid_points_are_refused_before_any_work():
    with pytest.raises(SweepError, match=r"axis 'nosuch': no parameter named 'nosuch'"):
        expand_points(parse_sweep({"axes": {"scale": [1.0], "nosuch": [1]}}))
    with pytest.raises(SweepError, match=r"axis 'furrows.bogus': furrows has no parameter 'bogus'"):
        expand_points(parse_sweep({"axes": {"furrows.bogus": [1]}}))
    with pytest.raises(SweepError, match=r"1 of 2 points are invalid, nothing was run; the first \(scale=5\):"
                                         r" FurrowParams.scale = 5.0 is out of range \[0.5, 2.0\]"):
        expand_points(parse_sweep({"axes": {"scale": [1.0, 5.0]}}))
    with pytest.raises(SweepError, match=r"base 'missing.ply': .*missing.ply: no such mesh file"):
        expand_points(parse_sweep({"axes": {"base": ["hand", "missing.ply"]}}))
    with pytest.raises(SweepError, match=r"set: FurrowParams.noise = 3 is out of range"):
        expand_points(parse_sweep({"set": ["noise=3"]}))
    # --list shows them instead
    pts = expand_points(parse_sweep({"axes": {"scale": [1.0, 5.0]}}), strict=False)
    assert pts[0].error is None and "out of range" in pts[1].error and pts[1].project is None


def test_one_and_one_point_zero_are_one_point():
    pts = expand_points(parse_sweep({"axes": {"scale": [1, 1.0, 1.5], "bump": [0, 0.0]}}))
    assert [p.values for p in pts] == [{"scale": 1.0, "bump": 0.0}, {"scale": 1.5, "bump": 0.0}]
    assert all(isinstance(v, float) for p in pts for v in p.values.values())
    # the same for a fixed setting: `scale=1` and `scale=1.0` are the same project, the same id
    a = expand_points(parse_sweep({"set": ["scale=1"], "axes": {"seed": [3]}}))
    b = expand_points(parse_sweep({"set": ["scale=1.0"], "axes": {"seed": [3]}}))
    assert a[0].id == b[0].id and a[0].project["furrows"]["scale"] == 1.0


@pytest.mark.serial
def test_grid_size_limit_is_checked_before_expansion():
    doc = {"axes": {"seed": {"start": 0, "stop": 999}, "scale": {"linspace": [0.5, 2.0, 1000]},
                    "bump": {"linspace": [0, 1, 1000]}}}
    t0 = time.perf_counter()
    with pytest.raises(SweepError, match=r"the sweep has 1000000000 points \(seed 1000 x scale 1000 x bump 1000\),"
                                         r" more than the limit of 10000; .*--max-points 1000000000"):
        expand_points(parse_sweep(doc))
    assert time.perf_counter() - t0 < 2.0  # counted, never made
    small = {"axes": {"seed": {"start": 0, "stop": 11}}}
    with pytest.raises(SweepError, match="more than the limit of 10"):
        expand_points(parse_sweep(small), max_points=10)
    assert len(expand_points(parse_sweep(small), max_points=12)) == 12
    with pytest.raises(SweepError, match="samples = 20"):
        expand_points(parse_sweep({"sampling": "random", "samples": 20, "axes": {"scale": {"low": 1, "high": 2}}}),
                      max_points=5)


def test_only_filters():
    from skinviz.sweep import select_points

    s = parse_sweep({"axes": {"scale": [1, 1.5], "furrows.seed": [1, 2], "base": ["hand", "foot"]}})
    pts = expand_points(s)

    def pick(*f):
        return sorted((p.values["base"], p.values["scale"], p.values["furrows.seed"]) for p in select_points(s, pts, f))

    assert pick("scale=1.5") == [("foot", 1.5, 1), ("foot", 1.5, 2), ("hand", 1.5, 1), ("hand", 1.5, 2)]
    assert pick("furrows.scale=1.5,seed=2") == [("foot", 1.5, 2), ("hand", 1.5, 2)]
    assert pick("scale=1,seed=1,base=foot") == [("foot", 1.0, 1)]  # 1 matches 1.0
    assert pick("scale=1,seed=1,base=foot", "scale=1.5,seed=2,base=hand") == [("foot", 1.0, 1), ("hand", 1.5, 2)]
    assert len(pick("bump=0.5")) == 8  # a parameter that is no axis: its fixed value
    with pytest.raises(SweepError, match=r"--only scale=1.2 matches none of the 8 points"):
        pick("scale=1.2")
    with pytest.raises(SweepError, match=r"--only 'sclae=1': no parameter named 'sclae'"):
        pick("sclae=1")
    with pytest.raises(SweepError, match=r"--only 'scale=9': FurrowParams.scale = 9 is out of range"):
        pick("scale=9")
    with pytest.raises(SweepError, match=r"expected NAME=VALUE"):
        pick("scale")


# --- running ------------------------------------------------------------------------------------

def _results(out: Path) -> dict[str, dict]:
    return {p.name: json.loads((p / "result.json").read_text()) for p in (out / "points").iterdir()
            if not p.name.startswith(".")}


def test_run_point_writes_a_complete_folder(tmp_path):
    from skinviz.project import Project

    proj = Project(part="hand")
    proj = proj.replace(projection=proj.projection.replace(resolution=64))
    rec = run_point(proj, ["height", "height0", "normal", "metrics"], tmp_path / "pt", values={"x": 1})
    names = {p.name for p in (tmp_path / "pt").iterdir()}
    assert names == {"height.png", "height0.png", "normal.png", "point.json", "result.json"}
    assert 0 < rec["metrics"]["coverage"] <= 1 and rec["stats"]["width"] == 64
    # per-field junctions from the rasterizer's segment records: exact, no same-field crossings
    assert rec["metrics"]["topology_exact"] == 1
    assert rec["metrics"]["crossings_1"] == 0 and rec["metrics"]["crossings_2"] == 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp")]
    from skinviz.analysis.metrics import read_height_image

    h = read_height_image(tmp_path / "pt" / "height.png")
    assert h.shape == (64, 64) and h.max() == 1.0 and h.min() < 1.0


BAD_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"  # opens (as a path) but fails to load, in the worker


def test_sweep_with_failures_and_reports(tmp_path):
    (tmp_path / "bad.obj").write_text(BAD_OBJ)
    text = TINY + 'base = ["hand", "bad.obj"]\n'
    s = load_sweep(write(tmp_path, text))
    out = tmp_path / "out"
    rep = run_sweep(s, out, workers=2, progress=False)
    # 2 seeds x 2 scales x (hand: done, bad.obj: fails in a worker)
    assert rep.points == rep.selected == 8 and rep.done == 4 and rep.failed == 4 and rep.pending == 0
    failed = {p.name: json.loads(p.read_text()) for p in (out / "failed").iterdir()}
    assert len(failed) == 4 and {f"{n}.json" for n in rep.errors} == set(failed)
    assert all("face index 9" in f["error"] and f["traceback"] for f in failed.values())
    df = collect_results(out)
    assert list(df["status"]).count("done") == 4 and list(df["status"]).count("failed") == 4
    assert {"furrows.scale", "projection.resolution", "coverage", "diamond_fraction", "t_junctions_1",
            "base", "furrows.seed"} <= set(df.columns) and "scale" not in df.columns and df.columns.is_unique
    import pandas as pd

    pq = pd.read_parquet(out / "results.parquet")
    assert len(pq) == 8 and (pq["status"] == "done").sum() == 4
    assert (out / "results.csv").exists() and (out / "contact_sheet.png").stat().st_size > 1000
    assert {p.name for p in (out / "plots").iterdir()} == {"furrows.seed.png", "furrows.scale.png", "base.png"}
    # a re-run retries only the failures (which fail again) and recomputes nothing else
    before = _results(out)
    rep2 = run_sweep(s, out, workers=1, progress=False, reports=False)
    assert rep2.done == 0 and rep2.skipped == 4 and rep2.failed == 4
    assert _results(out) == before
    # not retried: still failed, and counted so (not as skipped)
    rep3 = run_sweep(s, out, workers=1, progress=False, reports=False, retry_failed=False)
    assert rep3.skipped == 4 and rep3.failed == 0 and rep3.not_retried == 4
    # only the failed ones: a bad mesh made good
    (tmp_path / "bad.obj").write_text(BAD_OBJ.replace("f 1 2 9", "v 1 1 0.5\nf 1 2 3\nf 2 4 3"))
    rep4 = run_sweep(s, out, workers=1, progress=False, reports=False, rerun_failed=True)
    assert rep4.done == 4 and rep4.skipped == 4 and rep4.failed == 0 and not list((out / "failed").iterdir())


KILL_SWEEP = """
base = "hand"
set = ["resolution=128"]
outputs = ["height", "normal", "metrics"]
[axes]
seed = {start = 0, stop = 11}
"""


def test_killed_midway_then_resumed_does_every_point_once(tmp_path):
    sweep_file = write(tmp_path, KILL_SWEEP)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "skinviz.cli.sweep", "sweep", str(sweep_file), "-o", str(out),
           "--workers", "1", "--no-progress"]
    log = open(tmp_path / "stderr.txt", "wb")
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=log)
    deadline = time.monotonic() + 45
    try:
        while time.monotonic() < deadline:
            pts = out / "points"
            n = len([p for p in pts.iterdir() if not p.name.startswith(".")]) if pts.exists() else 0
            if n >= 3:
                break
            assert proc.poll() is None, \
                f"the sweep ended before it could be killed: {(tmp_path / 'stderr.txt').read_text()}"
            time.sleep(0.01)
        else:
            pytest.fail("no point finished in 45 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the coordinator and its worker, mid-point
        proc.wait()
        log.close()
    first = _results(out)
    assert 3 <= len(first) < 12
    run1 = {r["run"] for r in first.values()}
    assert len(run1) == 1

    s = load_sweep(sweep_file)
    rep = run_sweep(s, out, workers=2, progress=False)
    assert rep.skipped == len(first) and rep.done == 12 - len(first) and rep.failed == 0
    final = _results(out)
    assert len(final) == 12 and {p.name for p in expand_points(s)} == set(final)
    # the points finished before the kill were not recomputed; the rest were computed once, now
    for name, rec in first.items():
        assert final[name] == rec
    assert {r["run"] for n, r in final.items() if n not in first} == {rep.run_id}
    assert not [p for p in (out / "points").iterdir() if p.name.startswith(".")]
    done_events: dict[str, int] = {}
    for line in (out / "events.jsonl").read_text().splitlines():
        try:
            e = json.loads(line)
        except json.JSONDecodeError:  # the line being written when the process was killed
            continue
        if e.get("event") == "done":
            done_events[e["point"]] = done_events.get(e["point"], 0) + 1
    assert max(done_events.values()) == 1
    # and a third run is a no-op
    rep3 = run_sweep(s, out, workers=1, progress=False, reports=False)
    assert rep3.skipped == 12 and rep3.done == 0 and _results(out) == final


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.filterwarnings("ignore::ResourceWarning")
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_dask_local_cluster_gives_identical_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    s = load_sweep(write(tmp_path, TINY))
    local = run_sweep(s, tmp_path / "local", workers=2, progress=False, reports=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        dask = run_sweep(s, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False,
                         reports=False)
        workers = set(cluster.scheduler_info["workers"])
    assert local.done == dask.done == 4 and dask.failed == 0
    a, b = _results(tmp_path / "local"), _results(tmp_path / "dask")
    assert set(a) == set(b)
    for name in a:
        assert a[name]["metrics"] == b[name]["metrics"]
        assert a[name]["stats"] == b[name]["stats"]
        for f in ("height.png", "normal.png"):
            assert (tmp_path / "local" / "points" / name / f).read_bytes() == \
                   (tmp_path / "dask" / "points" / name / f).read_bytes()
    assert len(workers) == 2
    # the Dask workers really did the work (their pids are not this process's)
    assert all(r["worker"] != os.getpid() for r in b.values())


def test_lock_keeps_two_runs_apart(tmp_path):
    from skinviz.sweep.store import _Lock

    out = tmp_path / "out"
    out.mkdir()
    with _Lock(out / ".lock"):
        with pytest.raises(SweepError, match="another sweep is running"):
            run_sweep(Sweep(), out, progress=False)


def test_cli_list_and_metrics(tmp_path, capsys):
    from skinviz.cli.sweep import main

    assert main(["sweep", str(write(tmp_path, TINY)), "-o", str(tmp_path / "o"), "--list"]) == 0
    assert capsys.readouterr().out.count("--") == 4
    from skinviz.imageio import encode_image

    img = np.ones((40, 40))
    img[20, :] = 0.5
    img[:, 20] = 0.5
    (tmp_path / "h.png").write_bytes(encode_image(img, "png", "uint16"))
    assert main(["metrics", str(tmp_path / "h.png"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["crossings"] == 1 and res["endpoints"] == 0 and res["coverage"] == pytest.approx(79 / 1600)


def test_render_output(tmp_path):
    pytest.importorskip("vtk")
    s = parse_sweep({"set": ["resolution=64"], "outputs": ["render:wrinkles"], "axes": {"bump": [0.5]},
                     "render": {"size": [96, 72]}})
    rep = run_sweep(s, tmp_path / "o", workers=1, progress=False, reports=False)
    assert rep.done == 1, (tmp_path / "o" / "failed").iterdir() and [
        p.read_text() for p in (tmp_path / "o" / "failed").iterdir()]
    from skinviz.sweep.reports import _read_image

    (folder,) = [p for p in (tmp_path / "o" / "points").iterdir()]
    img = _read_image(folder / "render_wrinkles.png")
    assert img.shape == (72, 96, 3) and img.max() > 0.3  # the lit hand, not a black frame


def test_points_measure_what_noise_and_bump_change(tmp_path):
    """The furrow metrics are taken on the noise-free pattern; the relief metrics follow k_bump
    (the normal map's tilt) and k_noise (the height's spread), as a sweep of either needs."""
    from skinviz.project import Project

    base = Project(part="hand")
    base = base.replace(projection=base.projection.replace(resolution=128))

    def metrics(**furrows):
        p = base.replace(furrows=base.furrows.replace(**furrows))
        return run_point(p, ["metrics"], tmp_path / "-".join(f"{k}{v}" for k, v in furrows.items()),
                         values=furrows)["metrics"]

    flat, low, high = metrics(bump=0.0), metrics(bump=0.3), metrics(bump=0.9)
    assert flat["normal_tilt_mean_deg"] < 1e-3 < low["normal_tilt_mean_deg"] < high["normal_tilt_mean_deg"]
    assert low["coverage"] == high["coverage"]          # the furrows themselves do not change with bump
    quiet, noisy = metrics(noise=0.0), metrics(noise=0.3)
    assert noisy["relief_std"] > quiet["relief_std"]
