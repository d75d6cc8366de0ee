"""Issue 25: the output lock, staged frame folders swapped in whole, resume that checks every
listed file, symlinks in the output folder, spreadsheet-safe summary cells."""

from __future__ import annotations

import json
import logging
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.output import sinks
from photoelastic.pipeline.cli import main
from photoelastic.pipeline.config import load_config
from photoelastic.pipeline.lock import LOCK_FILE, OutputLocked, output_lock
from photoelastic.pipeline.runner import run
from synthetic_images import scenes
from synthetic_images.render import RenderOptions

#: two small frames of one loaded packing (a time series; its config beside them)
SCENE = {"frames": 2, "drift": 0.3, "rng": 7, "kind": "jammed", "n": 30, "radii": (14.0, 19.0),
         "loads": [{"disk": "top-centre", "fx": 0.0, "fy": 0.3}],
         "render": RenderOptions(layout="channels", noise=0.03)}


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory) -> Path:
    """The SCENE frames and config in a folder."""
    folder = tmp_path_factory.mktemp("scene")
    scenes.write_series(folder, **SCENE)
    return folder


def _cfg(scene_dir: Path, outputs=("disks", "contacts")):
    cfg = load_config(scene_dir / "config.toml")
    cfg.output.outputs = list(outputs)
    return cfg


def _first(scene_dir: Path) -> str:
    return sorted(scene_dir.glob("*.png"))[0].stem


def test_a_second_run_into_a_locked_folder_is_refused_naming_the_holder(scene_dir, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with output_lock(out) as me:
        with pytest.raises(OutputLocked) as info:
            run([str(scene_dir)], _cfg(scene_dir), out, write_report=False)
    msg = str(info.value)
    assert f"pid {me['pid']}" in msg and socket.gethostname() in msg and me["started"] in msg
    assert "\n" not in msg
    assert not any(p.name != LOCK_FILE for p in out.iterdir())   # nothing was written


def test_cli_refuses_a_locked_folder_in_one_line(scene_dir, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    with output_lock(out):
        code = main(["run", str(scene_dir), "-o", str(out), "--config",
                     str(scene_dir / "config.toml"), "--no-report", "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "in use by another run" in err[0], err


def test_a_dead_runs_lock_is_taken_over_with_a_log_line(scene_dir, tmp_path, caplog):
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_FILE).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(),
                                             "started": "2026-01-01T00:00:00+00:00"}))
    with caplog.at_level(logging.WARNING, logger="photoelastic"):
        res = run([str(scene_dir)], _cfg(scene_dir), out, write_report=False)
    assert res.exit_code == 0
    assert any(f"pid {dead.pid}" in r.getMessage() and "taking over" in r.getMessage()
               for r in caplog.records)
    assert (out / LOCK_FILE).read_text() == ""   # released: the next run takes no one over


def test_a_lock_of_another_host_is_not_taken_over(tmp_path):
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": 1, "host": "elsewhere.invalid",
                                                  "started": "x"}))
    with pytest.raises(OutputLocked, match="another host.*elsewhere.invalid"):
        with output_lock(tmp_path):
            pass


def test_a_symlinked_lock_file_is_refused(tmp_path):
    target = tmp_path / "secret"
    target.write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_FILE).symlink_to(target)
    with pytest.raises(OutputLocked, match="symlink"):
        with output_lock(out):
            pass
    assert target.read_text() == "keep"


def test_frame_json_records_each_files_size_and_hash(scene_dir, tmp_path):
    out = tmp_path / "out"
    run([str(scene_dir)], _cfg(scene_dir), out, write_report=False)
    folder = out / _first(scene_dir)
    info = json.loads((folder / schema.FRAME_FILE).read_text())
    assert set(info["files"]) == set(info["outputs"]) == {schema.DISKS_FILE,
                                                          schema.CONTACTS_FILE}
    for name, rec in info["files"].items():
        data = (folder / name).read_bytes()
        assert rec == {"size": len(data), "blake2b": sinks.digest(data)}
    assert not (out / ".photoelastic-tmp").exists()     # emptied and removed at the end


@pytest.mark.parametrize("tamper", ["edit", "truncate", "delete", "symlink"])
def test_resume_redoes_a_frame_whose_listed_file_changed(scene_dir, tmp_path, tamper):
    out = tmp_path / "out"
    cfg = _cfg(scene_dir)
    run([str(scene_dir)], cfg, out, write_report=False)
    path = out / _first(scene_dir) / schema.CONTACTS_FILE
    clean = path.read_bytes()
    if tamper == "edit":     # same size, other bytes
        path.write_bytes(clean[:-2] + (b"9" if clean[-2:-1] != b"9" else b"8") + clean[-1:])
    elif tamper == "truncate":
        path.write_bytes(clean[: len(clean) // 2])
    elif tamper == "delete":
        path.unlink()
    else:
        copy = tmp_path / "copy.csv"
        copy.write_bytes(clean)
        path.unlink()
        path.symlink_to(copy)
    res = run([str(scene_dir)], cfg, out, write_report=False)
    assert res.n_skipped == 1 and not res.rows[0]["resumed"]
    assert not path.is_symlink() and path.read_bytes() == clean


def test_a_symlinked_frame_folder_is_replaced_never_written_through(scene_dir, tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "mine.txt").write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    (out / _first(scene_dir)).symlink_to(outside, target_is_directory=True)
    res = run([str(scene_dir)], _cfg(scene_dir), out, write_report=False)
    assert res.exit_code == 0
    assert sorted(p.name for p in outside.iterdir()) == ["mine.txt"]
    folder = out / _first(scene_dir)
    assert not folder.is_symlink() and (folder / schema.DISKS_FILE).is_file()


def test_a_symlinked_staging_folder_is_not_followed(scene_dir, tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / ".photoelastic-tmp").symlink_to(outside, target_is_directory=True)
    res = run([str(scene_dir)], _cfg(scene_dir), out, write_report=False)
    assert res.exit_code == 0 and not any(outside.iterdir())


@pytest.mark.parametrize("exchange", [True, False])
def test_swap_in_replaces_a_folder_whole(tmp_path, monkeypatch, exchange):
    if not exchange:     # the portable path: the old folder renamed aside, then the new in
        monkeypatch.setattr(sinks, "_exchange", lambda a, b: False)
    final = tmp_path / "f"
    final.mkdir()
    (final / "old.csv").write_text("old")
    staged = tmp_path / ".tmp" / "f.abc"
    staged.mkdir(parents=True)
    (staged / "new.csv").write_text("new")
    sinks.swap_in(staged, final)
    assert [p.name for p in final.iterdir()] == ["new.csv"]
    assert not staged.exists() and not list((tmp_path / ".tmp").iterdir())


def test_spreadsheet_safe_prefixes_formula_starts_only():
    df = pd.DataFrame({"path": ["=cmd|x", "+1", "-A1", "@SUM(1)", "ok", "\ttab", None],
                       "n": [1, 2, 3, 4, 5, 6, 7]})
    safe = sinks.spreadsheet_safe(df, ("path",))
    assert list(safe["path"][:6]) == ["'=cmd|x", "'+1", "'-A1", "'@SUM(1)", "ok", "'\ttab"]
    assert pd.isna(safe["path"][6]) and list(safe["n"]) == list(df["n"])


def test_relative_input_named_like_a_formula_is_quoted_in_summary(scene_dir, tmp_path,
                                                                   monkeypatch):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(sorted(scene_dir.glob("*.png"))[0], folder / "=HYPERLINK(1).png")
    monkeypatch.chdir(folder)
    out = tmp_path / "out"
    run(["=HYPERLINK(1).png"], _cfg(scene_dir), out, write_report=False)
    summary = pd.read_csv(out / schema.SUMMARY_FILE, dtype=str, keep_default_na=False)
    assert list(summary["path"]) == ["'=HYPERLINK(1).png"]
    assert os.path.basename(summary["frame"][0])[0] not in "=+-@"


def test_terminal_output_shows_control_characters_inert(scene_dir, tmp_path, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "bad\x1b[2J\x1b]0;owned\x07.png").write_bytes(b"not an image at all")
    out = tmp_path / "out"
    code = main(["run", str(folder), "-o", str(out), "--config", str(scene_dir / "config.toml"),
                 "--no-report"])
    cap = capsys.readouterr()
    assert code == 1
    for text in (cap.out, cap.err):
        assert "\x1b" not in text and "\x07" not in text
    assert "\\x1b[2J" in cap.out     # shown, inert


def test_a_reference_frame_changed_in_place_makes_the_frames_stale(scene_dir, tmp_path):
    import cv2
    import numpy as np
    src = sorted(scene_dir.glob("*.png"))[0]
    reference = tmp_path / "reference.png"
    img = cv2.imread(str(src), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(reference), (img // 2).astype(np.uint8))
    cfg = _cfg(scene_dir)
    cfg.photo.reference = str(reference)
    out = tmp_path / "out"
    run([str(scene_dir)], cfg, out, write_report=False)
    assert run([str(scene_dir)], cfg, out, write_report=False).n_skipped == 2
    cv2.imwrite(str(reference), (img // 3).astype(np.uint8))     # same path, new content
    res = run([str(scene_dir)], cfg, out, write_report=False)
    assert res.n_skipped == 0
    moved = tmp_path / "moved.png"        # same content elsewhere: still current
    shutil.copy(reference, moved)
    cfg.photo.reference = str(moved)
    assert run([str(scene_dir)], cfg, out, write_report=False).n_skipped == 2


@pytest.mark.parametrize("what", ["folder", "text"])
def test_a_reference_that_is_not_an_image_is_refused_at_config_check(scene_dir, tmp_path,
                                                                     capsys, what):
    if what == "folder":
        ref = tmp_path / "refs"
        ref.mkdir()
        shutil.copy(sorted(scene_dir.glob("*.png"))[0], ref / "r.png")
    else:
        ref = tmp_path / "ref.png"
        ref.write_text("not an image")
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[detect]\nradius_min = 10\nradius_max = 12\n[photo]\nreference = '{ref}'\n")
    assert main(["config", "--check", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "photo.reference" in err[0]
    assert ("folder" in err[0]) == (what == "folder")


def test_a_zero_force_load_is_refused_at_config_check(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[detect]\nradius_min = 10\nradius_max = 12\n"
                   "[[loads]]\nx = 5.0\ny = 5.0\nfx = 0.0\nfy = 0.0\n")
    assert main(["config", "--check", str(cfg)]) == 2
    assert "loads[0].fx" in capsys.readouterr().err


@pytest.mark.parametrize("walls", ["left = 300.0\nright = 100.0", "top = 50.0\nbottom = 50.0"])
def test_inconsistent_walls_are_refused_at_config_check(tmp_path, capsys, walls):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[detect]\nradius_min = 10\nradius_max = 12\n[walls]\nmode = 'config'\n"
                   f"{walls}\n")
    assert main(["config", "--check", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "walls.left" in err or "walls.top" in err


def _dying_work(ref, cfg, out_dir, key, owner=None, log_setup=None):
    # runs in a pool worker: a frame named "die" kills its worker as the OOM killer would
    if ref.name.startswith("die"):
        os.kill(os.getpid(), 9)
    from photoelastic.pipeline.frame import process_frame
    return process_frame(ref, cfg, out_dir, key=key, owner=owner)


@pytest.mark.slow
def test_a_dead_pool_worker_fails_its_frame_alone(scene_dir, tmp_path, monkeypatch, caplog):
    from photoelastic.pipeline import executors
    folder = tmp_path / "in"
    folder.mkdir()
    src = sorted(scene_dir.glob("*.png"))[0]
    for name in ("a", "b", "die", "c", "d"):
        shutil.copy(src, folder / f"{name}.png")
    monkeypatch.setattr(executors, "_work", _dying_work)
    cfg = _cfg(scene_dir, outputs=("disks",))
    cfg.run.jobs = 2
    with caplog.at_level(logging.WARNING, logger="photoelastic"):
        res = run([str(folder)], cfg, tmp_path / "out", write_report=False, force_jobs=True)
    by = {r["frame"]: r for r in res.rows}
    assert by["die"]["status"] == "failed" and "worker process died" in by["die"]["error"]
    assert res.n_failed == 1 and [by[n]["status"] for n in "abcd"] == ["ok"] * 4
    assert any("pool is rebuilt" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("bad", ["local:0", "local:-3", "garbage", "tcp://host", "h:99999",
                                 "tcp://a b:80"])
def test_a_bad_scheduler_is_refused_before_any_work_naming_the_flag(scene_dir, tmp_path, capsys,
                                                                    bad):
    out = tmp_path / "out"
    code = main(["run", str(scene_dir), "-o", str(out), "--config",
                 str(scene_dir / "config.toml"), "--scheduler", bad, "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--scheduler" in err[0], err
    assert not out.exists()


def test_an_unreachable_scheduler_is_refused_within_seconds(scene_dir, tmp_path, capsys):
    import time

    from photoelastic.pipeline.config import ConfigError
    from photoelastic.pipeline.executors import check_reachable
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match="--scheduler: cannot reach"):
        check_reachable("tcp://192.0.2.1:8786", timeout=0.5)    # TEST-NET: never answers
    assert time.monotonic() - t0 < 2.0
    code = main(["run", str(scene_dir), "-o", str(tmp_path / "out"), "--config",
                 str(scene_dir / "config.toml"), "--scheduler", "tcp://127.0.0.1:1", "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--scheduler: cannot reach" in err[0], err


@pytest.mark.slow
def test_a_local_cluster_listens_on_localhost_only_without_the_dashboard():
    import http.client
    import urllib.error
    import urllib.request

    import psutil

    from photoelastic.pipeline.executors import dask_executor
    pytest.importorskip("dask.distributed")
    before = {c.laddr for c in psutil.net_connections("tcp") if c.status == "LISTEN"}
    submit, completed, close = dask_executor("local", 1, 1)
    try:
        me = psutil.Process()
        pids = {me.pid} | {p.pid for p in me.children(recursive=True)}
        new = [c for c in psutil.net_connections("tcp") if c.status == "LISTEN"
               and c.pid in pids and c.laddr not in before]
        assert new and all(c.laddr.ip == "127.0.0.1" for c in new), new
        pages = {"/health": 0, "/status": 0, "/info/main/workers.html": 0}
        for c in new:
            for page in pages:
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{c.laddr.port}{page}",
                                                timeout=2):
                        pages[page] += 1
                except (urllib.error.URLError, OSError, ValueError, http.client.HTTPException):
                    pass
        # the probe sees a page where there is one; no dashboard, no info pages anywhere
        assert pages["/health"] >= 1 and pages["/status"] == 0, pages
        assert pages["/info/main/workers.html"] == 0, pages
    finally:
        close()


def test_two_local_clusters_at_once_do_not_collide():
    # the scheduler's HTTP server took port 8787 even without the dashboard: a second run on
    # the machine got "Port 8787 is already in use" (a warning, an error under pytest; CI met
    # it with another test run beside it)
    from photoelastic.pipeline.executors import dask_executor
    pytest.importorskip("dask.distributed")
    first = dask_executor("local", 1, 1)
    try:
        second = dask_executor("local", 1, 1)
        second[2]()
    finally:
        first[2]()


def test_jobs_above_the_cores_are_capped_unless_forced(scene_dir, tmp_path, caplog):
    out = tmp_path / "out"
    cfg = _cfg(scene_dir, outputs=("disks",))
    run([str(scene_dir)], cfg, out, write_report=False)
    cfg.run.jobs = (os.cpu_count() or 1) + 10
    with caplog.at_level(logging.WARNING, logger="photoelastic"):
        run([str(scene_dir)], cfg, out, write_report=False)    # all resumed: no pool starts
    assert json.loads((out / schema.RUN_FILE).read_text())["jobs"] == os.cpu_count()
    assert any("above this machine's" in r.getMessage() for r in caplog.records)
    run([str(scene_dir)], cfg, out, write_report=False, force_jobs=True)
    assert json.loads((out / schema.RUN_FILE).read_text())["jobs"] == cfg.run.jobs


@pytest.mark.parametrize("body, key", [
    ("".join(f"[[loads]]\nx = {k}.0\ny = 1.0\nfx = 0.0\nfy = 1.0\n" for k in range(1001)),
     "loads: 1001 entries, more than the limit 1000"),
    ("[photo]\nreference = '" + "a" * 5000 + "'\n", "photo.reference: a string of 5000"),
    ("# " + "x" * 1_000_001 + "\n", "larger than a config can be"),
])
def test_config_size_limits_are_named(tmp_path, body, key):
    import time

    from photoelastic.pipeline.config import ConfigError
    path = tmp_path / "c.toml"
    path.write_text(body)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=key):
        load_config(path)
    assert time.perf_counter() - t0 < 1.0


def test_a_frame_above_the_pixel_limit_fails_alone(scene_dir, tmp_path):
    cfg = _cfg(scene_dir)
    cfg.input.max_pixels = 100
    res = run([str(scene_dir)], cfg, tmp_path / "out", write_report=False)
    assert res.n_failed == 2 and all("input.max_pixels" in r["error"] for r in res.rows)


def _corrupt_scan(src: Path, dst: Path) -> None:
    """A JPEG of ``src`` with a restart marker planted mid-scan (end marker intact): libjpeg
    says "Corrupt JPEG data" on stderr and decodes on."""
    import cv2
    ok, buf = cv2.imencode(".jpg", cv2.imread(str(src), cv2.IMREAD_UNCHANGED))
    data = bytearray(buf.tobytes())
    j = data.index(b"\xff\xda") + 2000
    data[j:j + 2] = b"\xff\xd3"
    dst.write_bytes(bytes(data))


def test_corrupt_jpeg_scan_data_makes_the_frame_suspect(scene_dir, tmp_path, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    src = sorted(scene_dir.glob("*.png"))[0]
    _corrupt_scan(src, folder / "bad.jpg")
    import cv2
    cv2.imwrite(str(folder / "good.jpg"), cv2.imread(str(src), cv2.IMREAD_UNCHANGED))
    out = tmp_path / "out"
    code = main(["run", str(folder), "-o", str(out), "--config", str(scene_dir / "config.toml"),
                 "--no-report", "--outputs", "disks"])
    cap = capsys.readouterr()
    assert code == 0 and "1 suspect" in cap.out and "suspect: bad" in cap.out
    bad = json.loads((out / "bad" / schema.FRAME_FILE).read_text())
    good = json.loads((out / "good" / schema.FRAME_FILE).read_text())
    assert bad["status"] == "suspect" and good["status"] == "ok"
    assert any("Corrupt JPEG data" in w for w in bad["warnings"])
    assert not any("decoder" in w for w in good["warnings"])
    summary = pd.read_csv(out / schema.SUMMARY_FILE, dtype=str)
    assert dict(zip(summary["frame"], summary["status"])) == {"bad": "suspect", "good": "ok"}
    res = run([str(folder)], _cfg(scene_dir, outputs=("disks",)), out, write_report=False)
    assert res.n_skipped == 2       # a suspect frame is current like an ok one


def test_non_finite_pixels_are_a_warning_of_the_frame(scene_dir, tmp_path):
    import cv2
    import numpy as np
    import tifffile
    img = cv2.imread(str(sorted(scene_dir.glob("*.png"))[0]), cv2.IMREAD_UNCHANGED)
    rgb = img[..., ::-1].astype(np.float32) / 255
    rgb[40:43, 50:52] = np.nan
    rgb[5, 5] = np.inf
    folder = tmp_path / "in"
    folder.mkdir()
    tifffile.imwrite(folder / "f.tif", rgb, photometric="rgb")
    out = tmp_path / "out"
    run([str(folder)], _cfg(scene_dir), out, write_report=False)
    info = json.loads((out / "f" / schema.FRAME_FILE).read_text())
    assert any("7 non-finite pixels" in w for w in info["warnings"]), info["warnings"]


def _no_space(*a, **k):
    import errno
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_full_disk_names_the_file_it_could_not_write(tmp_path, monkeypatch):
    monkeypatch.setattr(sinks.os, "fsync", _no_space)
    with pytest.raises(OSError) as info:
        sinks.write_atomic(tmp_path / "x.csv", b"a,b\n")
    assert info.value.filename == str(tmp_path / "x.csv") and info.value.errno == 28
    assert not list(tmp_path.iterdir())          # no temporary file left behind


@pytest.mark.parametrize("why", ["full", "read-only"])
def test_report_on_an_unwritable_folder_is_one_line(scene_dir, tmp_path, monkeypatch, capsys,
                                                    why):
    out = tmp_path / "out"
    run([str(scene_dir)], _cfg(scene_dir), out, write_report=False)
    if why == "full":
        monkeypatch.setattr(sinks.os, "fsync", _no_space)
    else:       # what mkstemp raises in a read-only folder (root ignores the mode bits)
        def denied(*a, dir=None, **k):
            raise PermissionError(13, "Permission denied", str(dir))
        monkeypatch.setattr(sinks.tempfile, "mkstemp", denied)
    assert main(["report", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write the report" in err[0], err
    assert ("No space left" if why == "full" else "Permission denied") in err[0], err


def test_run_does_not_print_a_report_it_did_not_build(scene_dir, tmp_path, monkeypatch, capsys):
    from photoelastic.pipeline import runner

    def broken(out):
        raise OSError(30, "Read-only file system", str(out / "report.html"))

    monkeypatch.setattr(runner, "build_report", broken)
    code = main(["run", str(scene_dir), "-o", str(tmp_path / "out"), "--config",
                 str(scene_dir / "config.toml"), "--outputs", "disks"])
    cap = capsys.readouterr()
    assert code == 0 and "report:  not built" in cap.out and "report.html" not in cap.out


def test_a_worker_of_a_run_that_lost_its_lock_does_not_put_its_frame_in_place(scene_dir,
                                                                               tmp_path):
    from photoelastic.io.listing import list_frames
    from photoelastic.pipeline.frame import process_frame
    out = tmp_path / "out"
    out.mkdir()
    with output_lock(out) as old:
        pass                       # the killed run's record; a new run holds the lock now
    with output_lock(out):
        ref = list_frames([str(scene_dir)], layout="channels")[0]
        res = process_frame(ref, _cfg(scene_dir), out, key="k", owner=old)
    assert res.row["status"] == "failed" and "lock" in res.row["error"]
    assert not (out / ref.name).exists()
    assert not any((out / ".photoelastic-tmp").iterdir())


def test_a_staging_folder_removed_meanwhile_is_not_remade(tmp_path):
    folder = tmp_path / "gone"
    sink = sinks.FolderSink(folder, create=False)
    with pytest.raises(FileNotFoundError):
        sink.text("a.txt", "x")
    assert not folder.exists()


def test_a_tampered_frame_json_naming_a_file_outside_is_not_current(scene_dir, tmp_path):
    out = tmp_path / "out"
    cfg = _cfg(scene_dir)
    run([str(scene_dir)], cfg, out, write_report=False)
    fj = out / _first(scene_dir) / schema.FRAME_FILE
    info = json.loads(fj.read_text())
    outside = tmp_path / "outside.csv"
    outside.write_bytes(b"x")
    info["outputs"].append("../../outside.csv")
    info["files"]["../../outside.csv"] = {"size": 1, "blake2b": sinks.digest(b"x")}
    fj.write_text(json.dumps(info))
    res = run([str(scene_dir)], cfg, out, write_report=False)
    assert res.n_skipped == 1 and not res.rows[0]["resumed"]
