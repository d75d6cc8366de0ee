"""The batch runner on real (small) synthetic folders: contract, failures, resume, subsets,
parallel and dask execution, and a run killed midway."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from photoelastic import contacts as contacts_pkg
from photoelastic import schema
from photoelastic.pipeline.config import ConfigError, load_config
from photoelastic.pipeline.runner import run
from synthetic_images import scenes
from synthetic_images.render import RenderOptions


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory) -> Path:
    """Three small frames of one loaded jammed packing (a time series), with its config."""
    folder = tmp_path_factory.mktemp("scene")
    scenes.write_series(folder, frames=3, drift=0.3, rng=5, kind="jammed", n=40,
                        radii=(14.0, 19.0), loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.3}],
                        render=RenderOptions(layout="channels", noise=0.03))
    return folder


def _cfg(scene_dir: Path, **over):
    cfg = load_config(scene_dir / "config.toml")
    for sect, vals in over.items():
        for k, v in vals.items():
            setattr(getattr(cfg, sect), k, v)
    return cfg


def _frames(scene_dir):
    return sorted(p for p in scene_dir.glob("*.png"))


def test_full_run_writes_the_contract(scene_dir, tmp_path):
    res = run([str(scene_dir)], _cfg(scene_dir), tmp_path / "out", write_report=True)
    assert res.exit_code == 0 and len(res.rows) == 3
    out = tmp_path / "out"
    for f in (schema.SUMMARY_FILE, schema.RUN_FILE, schema.REPORT_FILE):
        assert (out / f).is_file()
    name = _frames(scene_dir)[0].stem
    for f in (schema.DISKS_FILE, schema.CONTACTS_FILE, schema.FABRIC_FILE, schema.CURVES_FILE,
              schema.CHAINS_FILE, schema.SCORE_FILE, schema.OVERLAY_FILE, schema.FRAME_FILE):
        assert (out / name / f).is_file(), f
    disks = pd.read_csv(out / name / schema.DISKS_FILE)
    assert set(schema.DISK_COLUMNS) <= set(disks.columns) and schema.G2 in disks
    contacts = pd.read_csv(out / name / schema.CONTACTS_FILE)
    assert set(schema.CONTACT_COLUMNS) <= set(contacts.columns)
    assert (contacts.loc[contacts[schema.KIND] == schema.KIND_WALL, schema.J] < 0).all()
    fabric = pd.read_csv(out / name / schema.FABRIC_FILE)
    assert set(schema.FABRIC_COLUMNS) <= set(fabric.columns)
    assert set(fabric[schema.REGIME]) <= set(schema.REGIMES)
    curves = pd.read_csv(out / name / schema.CURVES_FILE)
    assert set(schema.CURVE_COLUMNS) <= set(curves.columns)
    chains = pd.read_csv(out / name / schema.CHAINS_FILE)
    assert set(schema.CHAIN_COLUMNS) <= set(chains.columns)
    info = json.loads((out / name / schema.FRAME_FILE).read_text())
    assert info["status"] == "ok" and set(info["timings"]) >= {"detect", "contacts", "fabric"}
    record = json.loads((out / schema.RUN_FILE).read_text())
    assert record["config"]["input"]["layout"] == "channels"
    assert {"numpy", "opencv", "photoelastic"} <= set(record["versions"])
    assert "platform" in record["machine"]


def test_bad_frame_fails_alone(scene_dir, tmp_path):
    folder = tmp_path / "mixed"
    folder.mkdir()
    good = _frames(scene_dir)[0]
    shutil.copy(good, folder / good.name)
    (folder / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    (folder / "empty.png").write_bytes(b"")
    res = run([str(folder)], _cfg(scene_dir), tmp_path / "out", write_report=True)
    assert res.exit_code == 1 and res.n_failed == 2
    summary = pd.read_csv(tmp_path / "out" / schema.SUMMARY_FILE)
    by = dict(zip(summary["frame"], summary["status"]))
    assert by == {good.stem: "ok", "broken": "failed", "empty": "failed"}
    # failed frames listed first (broken, empty) do not reorder the columns
    assert list(summary.columns[:7]) == ["frame", "path", "page", "status", "error",
                                         "seconds", "resumed"]
    assert "n_disks" in summary.columns
    for name in ("broken", "empty"):
        info = json.loads((tmp_path / "out" / name / schema.FRAME_FILE).read_text())
        assert info["status"] == "failed" and f"{name}.png" in info["error"]
        assert "\n" not in info["error"]
    assert "broken.png" in (tmp_path / "out" / schema.REPORT_FILE).read_text()


def test_resume_skips_current_frames_and_redoes_changed_ones(scene_dir, tmp_path):
    cfg = _cfg(scene_dir)
    out = tmp_path / "out"
    first = run([str(scene_dir)], cfg, out, write_report=False)
    assert first.n_skipped == 0
    again = run([str(scene_dir)], cfg, out, write_report=False)
    assert again.n_skipped == 3 and again.exit_code == 0
    cfg.chains.cone_deg = 30.0  # a science option changed: the folder is another config's
    before = (out / schema.RUN_FILE).read_bytes()
    with pytest.raises(ConfigError, match="another config.*--force"):
        run([str(scene_dir)], cfg, out, write_report=False)
    assert (out / schema.RUN_FILE).read_bytes() == before     # nothing touched
    forced = run([str(scene_dir)], cfg, out, force=True, write_report=False)
    assert forced.n_skipped == 0
    # the forced run's config is the folder's now: the same config resumes, jobs do not count
    cfg.run.jobs = 2
    assert run([str(scene_dir)], cfg, out, write_report=False).n_skipped == 3


def test_disks_and_contacts_only_skip_the_rest_with_reasons(scene_dir, tmp_path):
    cfg = _cfg(scene_dir, output={"outputs": ["disks", "contacts"]})
    res = run([str(_frames(scene_dir)[0])], cfg, tmp_path / "out", write_report=False)
    name = _frames(scene_dir)[0].stem
    info = json.loads((tmp_path / "out" / name / schema.FRAME_FILE).read_text())
    assert res.exit_code == 0
    assert set(info["timings"]) == {"load", "detect", "walls", "contacts"}
    for stage in ("photo", "fabric", "trace", "chains", "score", "overlay"):
        assert "not needed" in info["skipped"][stage]
    disks = pd.read_csv(tmp_path / "out" / name / schema.DISKS_FILE)
    assert schema.G2 not in disks
    assert not (tmp_path / "out" / name / schema.FABRIC_FILE).exists()


def test_no_load_point_skips_tracing_and_scoring(scene_dir, tmp_path):
    cfg = _cfg(scene_dir)
    cfg.loads = []
    run([str(_frames(scene_dir)[0])], cfg, tmp_path / "out", write_report=False)
    info = json.loads((tmp_path / "out" / _frames(scene_dir)[0].stem / schema.FRAME_FILE)
                      .read_text())
    assert info["status"] == "ok"
    assert "no load point" in info["skipped"]["loads"]
    for stage in ("trace", "score"):
        assert "skipped" in info["skipped"][stage]
    assert "fabric" in info["timings"]
    # without a load the chains are the strong network's (chains.without_load = "network"),
    # so the overlay of an unloaded-config frame still shows the image's chains
    from photoelastic.chains.extract import network_chains
    from photoelastic.pipeline.stages import valid_contacts
    folder = tmp_path / "out" / _frames(scene_dir)[0].stem
    assert "chains" in info["timings"] and "chains" not in info["skipped"]
    got = pd.read_csv(folder / schema.CHAINS_FILE)
    disks = pd.read_csv(folder / schema.DISKS_FILE)
    contacts = pd.read_csv(folder / schema.CONTACTS_FILE)
    # the overview keeps network_chains' own cone (Peters' 45 deg), not chains.cone_deg
    want = network_chains(disks, valid_contacts(contacts), k=cfg.chains.k,
                          min_grains=cfg.chains.min_grains)
    assert len(want) and (got[schema.LOAD] == -1).all()
    assert got[schema.DISK].tolist() == want[schema.DISK].tolist()
    cfg.chains.without_load = "none"
    run([str(_frames(scene_dir)[0])], cfg, tmp_path / "none", write_report=False)
    info = json.loads((tmp_path / "none" / _frames(scene_dir)[0].stem / schema.FRAME_FILE)
                      .read_text())
    assert "without_load" in info["skipped"]["chains"]
    assert schema.CHAINS_FILE not in info["outputs"]
    # the requested score says why there is none (README: "or why the frame was not scored")
    out = tmp_path / "out" / _frames(scene_dir)[0].stem
    score = json.loads((out / schema.SCORE_FILE).read_text())
    assert score["scored"] is False and score["reason"].startswith("loads: no load point")
    assert schema.SCORE_FILE in info["outputs"]
    summary = pd.read_csv(tmp_path / "out" / schema.SUMMARY_FILE)
    assert summary["score_reason"].iloc[0] == score["reason"]
    agg = json.loads((tmp_path / "out" / schema.RUN_FILE).read_text())["score_summary"]
    assert agg["n_frames"] == 1 and agg["n_scored"] == 0
    assert agg["not_scored"] == f"{score['reason']}: 1"


def test_run_record_aggregates_the_frame_scores(scene_dir, tmp_path, monkeypatch):
    # the "per-run aggregation": score.aggregate was written nowhere. This small
    # scene has no observed chain, so its frames get real scores of the score tests'
    # planted lattice scene, a different one per frame (one unscored)
    import photoelastic.score as score_mod
    from photoelastic.score.aggregate import aggregate
    from tests.helpers.score_scenes import planted_scene
    made = iter([planted_scene(), planted_scene(theta=40.0), None])
    real = score_mod.score_frame

    def fake(*args, **kw):
        sc = next(made)
        return score_mod.not_scored("no observed chain") if sc is None else real(*sc, n_walks=4)

    monkeypatch.setattr(score_mod, "score_frame", fake)
    out = tmp_path / "out"
    run([str(scene_dir)], _cfg(scene_dir), out, write_report=True)
    names = [p.stem for p in _frames(scene_dir)]
    scores = [json.loads((out / n / schema.SCORE_FILE).read_text()) for n in names]
    agg = json.loads((out / schema.RUN_FILE).read_text())["score_summary"]
    want = aggregate(scores)
    assert agg["n_frames"] == 3 and agg["n_scored"] == sum(s["scored"] for s in scores) == 2
    assert agg["not_scored"] == "no observed chain: 1" and agg["f1_w1_mean"] is not None
    assert set(agg) == set(want)
    for k, v in want.items():
        assert agg[k] == pytest.approx(v, rel=1e-9) if isinstance(v, float) else agg[k] == v, k
    html = (out / schema.REPORT_FILE).read_text()
    assert "score_summary" in html
    # the nulls' mean F1 beside the prediction's, so a skill can be read
    assert "fixed30_f1_w1_mean" in html and "f1_w1_mean" in html


@pytest.mark.slow
def test_process_pool_gives_the_same_tables_as_one_process(scene_dir, tmp_path):
    cfg = _cfg(scene_dir, output={"outputs": ["disks", "contacts", "fabric"]})
    run([str(scene_dir)], cfg, tmp_path / "one", write_report=False)
    cfg.run.jobs = 2
    res = run([str(scene_dir)], cfg, tmp_path / "two", write_report=False)
    assert res.exit_code == 0
    for p in _frames(scene_dir):
        for f in (schema.DISKS_FILE, schema.CONTACTS_FILE, schema.FABRIC_FILE):
            a = (tmp_path / "one" / p.stem / f).read_bytes()
            assert a == (tmp_path / "two" / p.stem / f).read_bytes()


@pytest.mark.slow
def test_dask_local_cluster_with_two_workers(scene_dir, tmp_path):
    import dask.distributed  # noqa: F401  (in the test extras: must be there)
    cfg = _cfg(scene_dir, output={"outputs": ["disks", "contacts"]})
    res = run([str(scene_dir)], cfg, tmp_path / "out", scheduler="local:2", write_report=False)
    assert res.exit_code == 0 and len(res.rows) == 3
    assert all(r["status"] == "ok" for r in res.rows)


@pytest.mark.slow
def test_quiet_cli_stays_quiet_on_a_dask_cluster(scene_dir, tmp_path):
    # importing distributed reset its logger to INFO over the CLI's -q: ~24 lines
    import subprocess
    import sys

    import dask.distributed  # noqa: F401  (in the test extras: must be there)
    res = subprocess.run([sys.executable, "-m", "photoelastic", "run",
                          str(_frames(scene_dir)[0]), "-o", str(tmp_path / "out"),
                          "--config", str(scene_dir / "config.toml"), "--outputs", "disks",
                          "--scheduler", "local:1", "-q", "--no-report"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert not [ln for ln in res.stderr.splitlines() if ln.startswith("INFO")], res.stderr


def test_frame_warnings_are_in_frame_json_and_name_the_frame_on_the_console(scene_dir,
                                                                           tmp_path):
    # an 11-frame run printed three identical, frame-less warnings, and frame.json said
    # nothing of them
    import io
    import logging

    from photoelastic.pipeline.frame import FrameNameFilter
    # what is tested is where a stage's warning goes; to raise one, a fixed tolerance of
    # -0.5 d leaves no candidate at all (below what a config accepts: set past the check)
    cfg = _cfg(scene_dir, contacts={"calibrate_gap": False}, output={"outputs": ["contacts"]})
    object.__setattr__(cfg.contacts, "gap_tol", -0.5)
    from photoelastic.output.report import build_report
    buf = io.StringIO()
    h = logging.StreamHandler(buf)
    h.addFilter(FrameNameFilter())
    root = logging.getLogger()
    root.addHandler(h)
    try:
        run([str(_frames(scene_dir)[0])], cfg, tmp_path / "out", write_report=False)
    finally:
        root.removeHandler(h)
    name = _frames(scene_dir)[0].stem
    info = json.loads((tmp_path / "out" / name / schema.FRAME_FILE).read_text())
    assert any(w.startswith("photoelastic.contacts.candidates: only 0 disk-disk contact candidates")
               for w in info["warnings"]), info["warnings"]
    assert f"[{name}] only 0 disk-disk contact candidates" in buf.getvalue()
    assert "only 0 disk-disk contact candidates" in build_report(tmp_path / "out").read_text()
    # outside a frame nothing is prefixed
    rec = logging.LogRecord("photoelastic", logging.WARNING, __file__, 0, "between frames",
                            None, None)
    assert FrameNameFilter().filter(rec) and rec.getMessage() == "between frames"


def test_time_series_keeps_track_ids(scene_dir, tmp_path):
    cfg = _cfg(scene_dir, output={"outputs": ["disks"]})
    cfg.run.series = True
    run([str(scene_dir)], cfg, tmp_path / "out", write_report=False)
    frames = [pd.read_csv(tmp_path / "out" / p.stem / schema.DISKS_FILE)
              for p in _frames(scene_dir)]
    from scipy.spatial import cKDTree
    a, b = frames[0], frames[-1]
    d, k = cKDTree(b[[schema.X, schema.Y]].to_numpy()).query(a[[schema.X, schema.Y]].to_numpy())
    close = d < 3.0  # the series drifts by well under a pixel per frame
    assert close.mean() > 0.95
    assert (a[schema.TRACK].to_numpy()[close] == b[schema.TRACK].to_numpy()[k[close]]).all()


def test_series_resume_links_to_the_stored_frames(scene_dir, tmp_path):
    # frames redone after a resume (here: two deleted) must link to the stored frame
    # before them, not restart their track ids at 0
    cfg = _cfg(scene_dir, output={"outputs": ["disks"]})
    cfg.run.series = True
    clean = tmp_path / "clean"
    run([str(scene_dir)], cfg, clean, write_report=False)
    out = tmp_path / "out"
    shutil.copytree(clean, out)
    names = [p.stem for p in _frames(scene_dir)]
    for name in names[1:]:
        shutil.rmtree(out / name)
    res = run([str(scene_dir)], cfg, out, write_report=False)
    assert res.n_skipped == 1
    for name in names[1:]:
        a = pd.read_csv(clean / name / schema.DISKS_FILE)
        b = pd.read_csv(out / name / schema.DISKS_FILE)
        pd.testing.assert_frame_equal(a, b)
        assert b[schema.TRACK].max() > 0


def test_series_resume_never_reuses_a_departed_disks_track_id(tmp_path, monkeypatch):
    # frame 0 holds disks at x = 40, 140, 240; the one at 240 leaves in frame 1; a disk
    # appears at 340 in frame 2. Rerun with frame 2 redone and frames 0-1 resumed, the new
    # disk took id 2, the departed one's: the next id came from the stored frame 1 only
    from photoelastic import detect
    folder = tmp_path / "frames"
    folder.mkdir()
    xs = {0: [40.0, 140.0, 240.0], 1: [40.0, 140.0], 2: [40.0, 140.0, 340.0]}
    for k in xs:
        img = np.zeros((100, 400), np.uint8)
        img[0, 0] = 10 * (k + 1)      # which frame the fake detector is looking at
        cv2.imwrite(str(folder / f"f{k}.png"), img)

    def fake(image, **kw):
        k = int(round(float(image[0, 0]) * 255 / 10)) - 1
        return pd.DataFrame({schema.ID: np.arange(len(xs[k])), schema.X: xs[k],
                             schema.Y: 50.0, schema.R: 10.0})

    monkeypatch.setattr(detect, "disks", fake)
    cfg = load_config(None)
    cfg.detect.radius_min, cfg.detect.radius_max = 8.0, 12.0
    cfg.run.series = True
    cfg.output.outputs = ["disks"]
    out = tmp_path / "out"
    run([str(folder)], cfg, out, write_report=False)
    first = pd.read_csv(out / "f2" / schema.DISKS_FILE)[schema.TRACK].tolist()
    shutil.rmtree(out / "f2")
    res = run([str(folder)], cfg, out, write_report=False)
    assert res.n_skipped == 2
    again = pd.read_csv(out / "f2" / schema.DISKS_FILE)[schema.TRACK].tolist()
    assert first == again == [0, 1, 3]


def test_frame_interrupted_under_another_config_leaves_the_old_frame_whole(scene_dir, tmp_path,
                                                                         monkeypatch):
    # config A finishes; a run with config B (forced: the folder holds A's results) is
    # killed after B's disks.csv was written: B's files stay in its staging folder, so A's
    # frame folder is whole, still A's (its key), and A's rerun resumes it
    cfg_a = _cfg(scene_dir)
    out = tmp_path / "out"
    run([str(scene_dir)], cfg_a, out, write_report=False)
    clean = {p.stem: pd.read_csv(out / p.stem / schema.DISKS_FILE) for p in _frames(scene_dir)}
    cfg_b = _cfg(scene_dir, detect={"refine": False})

    def killed(*a, **k):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(contacts_pkg, "find_contacts", killed)
        with pytest.raises(KeyboardInterrupt):
            run([str(scene_dir)], cfg_b, out, force=True, write_report=False)
    first = _frames(scene_dir)[0].stem
    staged = list((out / ".photoelastic-tmp").glob(f"{first}.*/{schema.DISKS_FILE}"))
    assert len(staged) == 1 and not pd.read_csv(staged[0]).equals(clean[first])  # B's
    pd.testing.assert_frame_equal(pd.read_csv(out / first / schema.DISKS_FILE), clean[first])
    # run.json records B's config now (the forced run), so A's rerun is refused without
    # --force; the run's record of B's config removed, A's frames resume as A's
    with pytest.raises(ConfigError, match="another config"):
        run([str(scene_dir)], cfg_a, out, write_report=False)
    (out / schema.RUN_FILE).unlink()
    res = run([str(scene_dir)], cfg_a, out, write_report=False)
    assert res.n_skipped == 3 and not (out / ".photoelastic-tmp").exists()
    pd.testing.assert_frame_equal(pd.read_csv(out / first / schema.DISKS_FILE), clean[first])


@pytest.mark.slow
def test_killed_run_leaves_no_half_written_file_and_resumes(scene_dir, tmp_path):
    folder = tmp_path / "many"
    folder.mkdir()
    src = _frames(scene_dir)[0]
    for k in range(12):
        shutil.copy(src, folder / f"f_{k}.png")
    out = tmp_path / "out"
    cfg_path = scene_dir / "config.toml"
    cmd = [sys.executable, "-m", "photoelastic", "run", str(folder), "-o", str(out),
           "--config", str(cfg_path), "--no-report", "-q"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # kill once a few frames are done, mid-frame
        done = list(out.glob("*/" + schema.FRAME_FILE)) if out.exists() else []
        if len(done) >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None and len(done) < 12, "the run must be killed mid-way"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    for f in out.rglob("*"):
        if f.is_file() and not f.name.endswith(".part"):
            if f.suffix == ".json":
                json.loads(f.read_text())          # complete JSON, never truncated
            elif f.suffix == ".csv":
                pd.read_csv(f)                       # complete table
    res = run([str(folder)], load_config(cfg_path), out, write_report=False)
    assert res.exit_code == 0 and len(res.rows) == 12
    assert res.n_skipped >= 3
    assert not list(out.rglob("*.part"))


def _many(scene_dir, tmp_path, n=12):
    folder = tmp_path / "many"
    folder.mkdir()
    src = _frames(scene_dir)[0]
    for k in range(n):
        shutil.copy(src, folder / f"f_{k:02d}.png")
    return folder


def _wait_frames(out, n, proc, timeout=120):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        done = list(out.glob("*/" + schema.FRAME_FILE)) if out.exists() else []
        if len(done) >= n or proc.poll() is not None:
            return done
        time.sleep(0.05)
    return []


@pytest.mark.slow
@pytest.mark.parametrize("sig, jobs", [(signal.SIGINT, 1), (signal.SIGTERM, 2)])
def test_interrupted_run_records_what_it_finished(scene_dir, tmp_path, sig, jobs):
    # Ctrl-C, or a scheduler's SIGTERM: one line, the finished frames' records written,
    # the rest listed as not run, no worker left behind, and a rerun resumes
    folder = _many(scene_dir, tmp_path)
    out = tmp_path / "out"
    cfg_path = scene_dir / "config.toml"
    cmd = [sys.executable, "-m", "photoelastic", "run", str(folder), "-o", str(out),
           "--config", str(cfg_path), "--no-report", "-q", "--jobs", str(jobs)]
    # the child gets the default SIGINT disposition: a test run launched in the background
    # (nohup ... &) ignores SIGINT, the child inherits that, Python then installs no
    # KeyboardInterrupt handler and the run finishes with 0 (seen in three local runs)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    done = _wait_frames(out, 3, proc)
    assert proc.poll() is None and 3 <= len(done) < 12, "the run must be stopped mid-way"
    # Ctrl-C reaches the whole foreground group; a SIGTERM only the main process
    (os.killpg if sig == signal.SIGINT else os.kill)(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    record = json.loads((out / schema.RUN_FILE).read_text())
    assert record["interrupted"] is True
    status = [f["status"] for f in record["frame_status"]]
    # a frame a worker finished as the signal came may be listed as not run (its result had
    # not reached the runner; seen once in a full run on a loaded machine): the rerun
    # resumes it from its outputs
    assert status.count("ok") >= len(done) - jobs
    assert set(status) <= {"ok", schema.STATUS_NOT_RUN}
    assert len(pd.read_csv(out / schema.SUMMARY_FILE)) == 12
    deadline = time.monotonic() + 10   # the workers leave with the run
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("worker processes outlived the interrupted run")
    res = run([str(folder)], load_config(cfg_path), out, write_report=False)
    assert res.exit_code == 0 and res.n_skipped >= max(len(done), status.count("ok"))


@pytest.mark.slow
def test_worker_warnings_reach_the_console(scene_dir, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for p in _frames(scene_dir)[:2]:
        shutil.copy(p, folder / p.name)
    (folder / "broken.png").write_bytes(b"not a png")
    cmd = [sys.executable, "-m", "photoelastic", "run", str(folder), "-o", str(tmp_path / "o"),
           "--config", str(scene_dir / "config.toml"), "--no-report", "--jobs", "2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    # the worker's own log line (the parent only prints its summary line "failed: ...")
    assert "photoelastic.pipeline.frame: frame broken failed" in proc.stderr, proc.stderr


def test_radius_range_beyond_the_frame(scene_dir, tmp_path, caplog):
    # the frames are 40-disk scenes of a few hundred px: rmax 3000 px is capped (it took
    # minutes and GiBs uncapped), rmin 3000 px cannot be a disk here: none, with a warning
    cfg = _cfg(scene_dir, detect={"radius_min": 12.0, "radius_max": 3000.0},
               output={"outputs": ["disks"]})
    with caplog.at_level("WARNING", logger="photoelastic.pipeline"):
        res = run([str(_frames(scene_dir)[0])], cfg, tmp_path / "a", write_report=False)
    assert res.exit_code == 0 and res.rows[0]["n_disks"] > 0
    assert any("radius_max" in r.getMessage() and "capped" in r.getMessage()
               for r in caplog.records)
    cfg = _cfg(scene_dir, detect={"radius_min": 3000.0, "radius_max": 4000.0},
               output={"outputs": ["disks"]})
    caplog.clear()
    with caplog.at_level("WARNING", logger="photoelastic.pipeline"):
        res = run([str(_frames(scene_dir)[0])], cfg, tmp_path / "b", write_report=False)
    assert res.rows[0]["status"] == "ok" and res.rows[0]["n_disks"] == 0
    assert any("radius_min" in r.getMessage() and "fits" in r.getMessage()
               for r in caplog.records)


def test_missing_reference_frame_is_named_before_any_work(scene_dir, tmp_path):
    from photoelastic.pipeline.config import ConfigError
    cfg = _cfg(scene_dir, photo={"reference": str(tmp_path / "nonexist.png")})
    with pytest.raises(ConfigError, match="photo.reference"):
        run([str(scene_dir)], cfg, tmp_path / "out", write_report=False)
    assert not (tmp_path / "out").exists()


def test_contact_g2_does_not_depend_on_the_requested_outputs(scene_dir, tmp_path):
    # the contacts stage's own probes differed from the photo stage's by up to 38 %, so
    # contacts.csv's g2 changed with --outputs (and with contacts.validate)
    frame = [str(_frames(scene_dir)[0])]
    run(frame, _cfg(scene_dir), tmp_path / "all", write_report=False)
    run(frame, _cfg(scene_dir, output={"outputs": ["disks", "contacts"]}), tmp_path / "two",
        write_report=False)
    name = _frames(scene_dir)[0].stem
    a = pd.read_csv(tmp_path / "all" / name / schema.CONTACTS_FILE)
    b = pd.read_csv(tmp_path / "two" / name / schema.CONTACTS_FILE)
    assert len(a) == len(b) > 0
    np.testing.assert_allclose(a[schema.G2], b[schema.G2], rtol=1e-6)
    # nor on validation being off (then every candidate is a row: compare the shared ones)
    run(frame, _cfg(scene_dir, output={"outputs": ["disks", "contacts"]},
                    contacts={"validate": False}), tmp_path / "nov", write_report=False)
    c = pd.read_csv(tmp_path / "nov" / name / schema.CONTACTS_FILE)
    m = a.merge(c, on=[schema.I, schema.J], suffixes=("", "_c"))
    assert len(m) == len(a)
    np.testing.assert_allclose(m[schema.G2], m[schema.G2 + "_c"], rtol=1e-6)


def test_hostile_file_name_stays_inert_in_the_report(scene_dir, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    evil = "<img src=x onerror=alert(1)>"
    shutil.copy(_frames(scene_dir)[0], folder / f"{evil}.png")
    out = tmp_path / "out"
    cfg = _cfg(scene_dir, output={"outputs": ["disks", "overlay"]})
    res = run([str(folder)], cfg, out)
    assert res.exit_code == 0
    html = (out / schema.REPORT_FILE).read_text()
    assert evil not in html and "&lt;img src=x onerror=alert(1)&gt;" in html
    # every output stays inside OUT
    inside = out.resolve()
    for f in out.rglob("*"):
        assert inside in f.resolve().parents or f.resolve() == inside


def test_parquet_tables_when_asked(scene_dir, tmp_path):
    import pyarrow  # noqa: F401  (in the test extras: must be there)
    cfg = _cfg(scene_dir, output={"outputs": ["disks", "contacts", "fabric"],
                                  "table_format": "parquet"})
    res = run([str(_frames(scene_dir)[0])], cfg, tmp_path / "out")
    assert res.exit_code == 0
    folder = tmp_path / "out" / _frames(scene_dir)[0].stem
    disks = pd.read_parquet(folder / "disks.parquet")
    assert set(schema.DISK_COLUMNS) <= set(disks.columns) and len(disks) > 10
    assert not (folder / schema.DISKS_FILE).exists()
    info = json.loads((folder / schema.FRAME_FILE).read_text())
    assert "disks.parquet" in info["outputs"]
    again = run([str(_frames(scene_dir)[0])], cfg, tmp_path / "out")  # resume sees parquet files
    assert again.n_skipped == 1


def test_roi_run_matches_the_full_run_inside_the_roi(scene_dir, tmp_path):
    frame = _frames(scene_dir)[0]
    run([str(frame)], _cfg(scene_dir), tmp_path / "full", write_report=False)
    full = pd.read_csv(tmp_path / "full" / frame.stem / schema.DISKS_FILE)
    h, w = cv2.imread(str(frame)).shape[:2]
    roi = [0, 0, w // 2, h]
    cfg = _cfg(scene_dir, run={"roi": roi})
    res = run([str(frame)], cfg, tmp_path / "roi", write_report=False)
    assert res.exit_code == 0
    part = pd.read_csv(tmp_path / "roi" / frame.stem / schema.DISKS_FILE)
    # a disk cut by the ROI's edge keeps the centre of its whole circle, maybe just outside
    assert len(part) and (part[schema.X] - part[schema.R] < w // 2).all()
    # whole disks well inside the ROI: the same disks and G^2. Detection normalises the
    # crop by its own intensity percentiles, so the fits move (measured: <= 0.035 px,
    # radii <= 0.017 px) and with them the disk means of G^2, which is steep near the
    # contacts (measured: <= 1.0 %; 3 % allowed). The map itself equals the full frame's
    # inside the ROI exactly (test_pipeline_plan).
    inner = full[(full[schema.X] + full[schema.R] < w // 2 - 3) & ~full[schema.BORDER]]
    assert len(inner) >= 5
    for _, row in inner.iterrows():
        d = np.hypot(part[schema.X] - row[schema.X], part[schema.Y] - row[schema.Y])
        k = int(np.argmin(d))
        assert d.iloc[k] < 0.05 and abs(part[schema.R].iloc[k] - row[schema.R]) < 0.05
        assert part[schema.G2].iloc[k] == pytest.approx(row[schema.G2], rel=0.03)


def test_frame_json_records_the_walls_used(scene_dir, tmp_path):
    # the walls were drawn on the overlay but written nowhere
    cfg = _cfg(scene_dir, walls={"mode": "config", "left": 3.0, "bottom": 250.0},
               output={"outputs": ["disks", "contacts"]})
    run([str(_frames(scene_dir)[0])], cfg, tmp_path / "out", write_report=False)
    info = json.loads((tmp_path / "out" / _frames(scene_dir)[0].stem / schema.FRAME_FILE)
                      .read_text())
    walls = {w["name"]: w for w in info["walls"]}
    assert walls["left"]["id"] == -1 and walls["left"]["x0"] == 3.0 and walls["left"]["nx"] == 1.0
    assert walls["bottom"]["id"] == -4 and walls["bottom"]["y0"] == 250.0
