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


def test_set_overrides_the_file_and_is_checked_like_it(tmp_path, capsys):
    import json
    cfg = tmp_path / "c.toml"
    cfg.write_text("[detect]\nradius_min = 10\nradius_max = 20\n")
    assert main(["config", "--check", str(cfg), "--set", "detect.radius_min=14",
                 "--set", "input.layout=channels", "--set", "run.roi=[0, 0, 50, 60]"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["detect"]["radius_min"] == 14 and got["detect"]["radius_max"] == 20
    assert got["input"]["layout"] == "channels" and got["run"]["roi"] == [0, 0, 50, 60]
    # the same messages as the file's, saying the key came with --set
    for item, needle in (("detect.radius_mn=3", "detect.radius_mn: unknown key"),
                         ("detect.radius_min=-3", "below the minimum"),
                         ("detect.radius_min=abc", "detect.radius_min"),
                         ("detect", "expected section.key=value")):
        assert main(["config", "--check", str(cfg), "--set", item]) == 2
        err = capsys.readouterr().err
        assert needle in err and "--set" in err and len(err.strip().splitlines()) == 1, err
    # run takes it too, before any work
    out = tmp_path / "out"
    assert main(["run", str(tmp_path), "-o", str(out), "--config", str(cfg),
                 "--set", "detect.radius_max=1"]) == 2
    assert "radius" in capsys.readouterr().err and not out.exists()


def test_config_template_is_a_commented_config_of_every_key(tmp_path, capsys):
    import tomllib

    from photoelastic.pipeline.config import Config, config_to_dict, load_config
    dest = tmp_path / "rig.toml"
    assert main(["config", "--template", str(dest)]) == 0
    text = dest.read_text()
    # every key is in it (commented out), and as written it is the defaults
    for section, keys in config_to_dict(Config()).items():
        if isinstance(keys, dict):
            assert f"[{section}]" in text
            for key in keys:
                assert f"# {key} =" in text, (section, key)
    assert tomllib.loads(text) == {s: {} for s, v in config_to_dict(Config()).items()
                                   if isinstance(v, dict)}
    assert config_to_dict(load_config(dest)) == config_to_dict(Config())
    # an uncommented default line is a valid config line
    first = next(line for line in text.splitlines() if line.startswith("# radius_max ="))
    assert "unset" in first
    line = next(line for line in text.splitlines() if line.startswith("# min_quality ="))
    dest2 = tmp_path / "two.toml"
    dest2.write_text(f"[detect]\n{line[2:]}\n")
    assert load_config(dest2).detect.min_quality == Config().detect.min_quality
    # never overwrites; without a file it prints
    assert main(["config", "--template", str(dest)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["config", "--template"]) == 0
    assert "[detect]" in capsys.readouterr().out


def test_parquet_without_pyarrow_is_refused_at_check(tmp_path, capsys, monkeypatch):
    import importlib.util
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "pyarrow" else real(name, *a))
    cfg = tmp_path / "c.toml"
    cfg.write_text("[detect]\nradius_min = 10\nradius_max = 20\n[output]\n"
                   "table_format = \"parquet\"\n")
    assert main(["config", "--check", str(cfg)]) == 2
    assert "pyarrow" in capsys.readouterr().err
