"""Command line: usage errors exit 2 naming the key or flag, before any work starts."""

from __future__ import annotations

import subprocess
import sys

import pytest

from photoelastic.pipeline.cli import main


def test_bad_config_key_is_named_and_nothing_is_written(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[detect]\nradius_mim = 3\n")
    out = tmp_path / "out"
    assert main(["run", str(tmp_path), "-o", str(out), "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "detect.radius_mim" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("args, needle", [
    (["--outputs", "disks,fabrik"], "--outputs"),
    (["--jobs", "0"], "--jobs"),
])
def test_bad_flags_are_named(tmp_path, capsys, args, needle):
    assert main(["run", str(tmp_path), "-o", str(tmp_path / "o"), *args]) == 2
    assert needle in capsys.readouterr().err


def test_missing_input_is_a_usage_error(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[detect]\nradius_min = 10\nradius_max = 20\n")
    assert main(["run", str(tmp_path / "nothing_here"), "-o", str(tmp_path / "o"),
                 "--config", str(cfg)]) == 2
    assert "nothing_here" in capsys.readouterr().err


def test_config_reference_and_check(tmp_path, capsys):
    assert main(["config"]) == 0
    assert "`detect.radius_min`" in capsys.readouterr().out
    good = tmp_path / "g.toml"
    good.write_text("[run]\njobs = 2\n[detect]\nradius_min = 10\nradius_max = 14\n")
    assert main(["config", "--check", str(good)]) == 0
    assert '"jobs": 2' in capsys.readouterr().out
    # without a radius range the run estimates one (detect.radius_auto, the default); with
    # the estimate turned off, what `run` refuses before any work --check refuses too
    bare = tmp_path / "b.toml"
    bare.write_text("[run]\njobs = 2\n")
    assert main(["config", "--check", str(bare)]) == 0
    capsys.readouterr()
    bare.write_text("[run]\njobs = 2\n[detect]\nradius_auto = false\n")
    assert main(["config", "--check", str(bare)]) == 2
    assert "detect.radius_min" in capsys.readouterr().err


def test_python_dash_m_entry_point():
    res = subprocess.run([sys.executable, "-m", "photoelastic", "--version"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.startswith("photoelastic ")


def test_missing_radius_range_is_named_before_any_work(tmp_path, capsys):
    import cv2
    import numpy as np
    cv2.imwrite(str(tmp_path / "f.png"), np.zeros((8, 8), np.uint8))
    out = tmp_path / "o"
    assert main(["run", str(tmp_path / "f.png"), "-o", str(out)]) == 2
    assert "detect.radius_min" in capsys.readouterr().err
    assert not (out / "f").exists()


@pytest.mark.slow
def test_a_reader_that_leaves_early_is_not_a_traceback(tmp_path):
    # `photoelastic config --check FILE | head` ended in a BrokenPipeError traceback, rc 1
    cfg = tmp_path / "c.toml"
    cfg.write_text("[detect]\nradius_min = 10\nradius_max = 20\n")
    proc = subprocess.Popen([sys.executable, "-m", "photoelastic", "config", "--check",
                             str(cfg)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                  # the reader is gone before the first write
    with proc.stderr:
        err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0 and "Traceback" not in err, err


def test_synth_usage_names_the_command_it_was_called_as(capsys):
    with pytest.raises(SystemExit):
        main(["synth", "--help"])
    assert capsys.readouterr().out.startswith("usage: photoelastic synth")


def test_every_mistake_of_a_config_file_is_named_at_once(tmp_path, capsys):
    # one run per mistake: the check stopped at the first bad key or value
    cfg = tmp_path / "c.toml"
    cfg.write_text('[input]\nlayout = "channel"\n[detect]\nradius = 30\nradius_min = 10\n'
                   'radius_max = "x"\n')
    assert main(["config", "--check", str(cfg)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all(ln.startswith(f"photoelastic: error: {cfg}: ") for ln in lines)
    assert ["input.layout" in lines[0], "detect.radius:" in lines[1],
            "detect.radius_max" in lines[2]] == [True] * 3
