"""Config: defaults, TOML round trip, and errors that name the key."""

from __future__ import annotations

import pytest

from photoelastic.pipeline.config import (
    Config,
    ConfigError,
    config_from_dict,
    config_to_dict,
    load_config,
)
from photoelastic.pipeline.config_doc import reference


def test_defaults_validate_and_round_trip():
    cfg = Config()
    again = config_from_dict(config_to_dict(cfg))
    assert again == cfg


def test_toml_file_loads(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("""
[input]
layout = "channels"
crosstalk = 0.1
[detect]
radius_min = 20
radius_max = 30
[[loads]]
x = 10.0
y = 5
fx = 0
fy = 1
[[loads]]
x = 50
y = 5
along = "inward"
""")
    cfg = load_config(p)
    assert cfg.input.layout == "channels" and cfg.input.crosstalk == 0.1
    assert cfg.detect.radius_min == 20.0 and isinstance(cfg.detect.radius_min, float)
    assert len(cfg.loads) == 2 and cfg.loads[1].along == "inward"


@pytest.mark.parametrize("data, key", [
    ({"detect": {"radius_mim": 3}}, "detect.radius_mim"),           # unknown key (typo)
    ({"bogus": {}}, "bogus"),                                         # unknown section
    ({"detect": {"refine": "yes"}}, "detect.refine"),                 # wrong type
    ({"input": {"layout": "stereo"}}, "input.layout"),                # not a choice
    ({"input": {"crosstalk": 1.5}}, "input.crosstalk"),               # out of range
    ({"run": {"jobs": 0}}, "run.jobs"),                               # below minimum
    ({"run": {"jobs": 1.5}}, "run.jobs"),                             # float for int
    ({"detect": {"radius_min": 30, "radius_max": 20}}, "detect.radius_min"),
    ({"loads": [{"x": 1, "y": 2}]}, "loads[0]"),                      # no force, no 'along'
    ({"loads": [{"y": 2, "fx": 0, "fy": 1}]}, "loads[0].x"),          # required key missing
    ({"output": {"outputs": ["disks", "fabrik"]}}, "output.outputs"),
    ({"score": {"widths": [0.5, -1]}}, "score.widths"),
    ({"score": {"widths": [0.5, 0.5000001]}}, "score.widths"),    # one score key for both
    ({"score": {"widths": []}}, "score.widths"),                      # no width at all
    ({"output": {"outputs": []}}, "output.outputs"),                  # nothing written
    ({"detect": {"radius_min": float("inf"), "radius_max": float("inf")}},
     "detect.radius_min"),                                          # not finite
    ({"input": {"layout": "paired", "particle_token": "_a", "fringe_token": "_a"}},
     "input.particle_token"),
    ({"run": {"roi": [10, 10, 5, 20]}}, "run.roi"),
])
def test_errors_name_the_key(data, key):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    lines = str(err.value).splitlines()     # one line per problem, the first names the key
    assert key in lines[0] and all(ln.startswith("config: ") for ln in lines)


def test_bad_toml_and_missing_file_name_the_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[detect\nradius_min = 3")
    with pytest.raises(ConfigError, match="broken.toml"):
        load_config(p)
    with pytest.raises(ConfigError, match="nope.toml"):
        load_config(tmp_path / "nope.toml")


def test_reference_lists_every_section():
    text = reference()
    for key in ("input.layout", "detect.radius_min", "contacts.gap_tol", "fabric.loop_centre",
                "[[loads]].x", "trace.elliptic", "chains.cone_deg", "score.widths", "run.jobs"):
        assert f"`{key}`" in text


def test_reference_defaults_are_toml_that_gives_the_defaults():
    # the reference showed Python reprs (True, None, 'x'): copied into a config they were
    # not TOML
    import re
    import tomllib

    from photoelastic.pipeline.config import Config
    cfg = Config()
    n = 0
    for key, lit in re.findall(r"^\| `([^`]+)` \| `([^`]+)` \|", reference(), flags=re.M):
        if key.startswith("[[") or lit in ("unset", "required"):
            continue
        obj = cfg
        for part in key.split("."):
            obj = getattr(obj, part)
        want = list(obj) if isinstance(obj, tuple) else obj
        assert tomllib.loads(f"v = {lit}")["v"] == want, key
        n += 1
    assert n > 50


@pytest.mark.parametrize("section, key, value", [
    ("photo", "f_sigma", -5), ("detect", "radius_min", "45"), ("input", "layout", "tripple"),
    ("contacts", "gap_dip", 2.0), ("run", "jobs", 1.5), ("output", "outputs", ["disks", 3]),
])
def test_options_set_from_python_are_checked_with_the_loaders_message(tmp_path, section, key,
                                                                      value):
    # a config built in Python was not checked: f_sigma = -5 failed the frame later and
    # radius_min = "45" ran. The message is the loader's for the same value in a file
    from photoelastic.pipeline.config import Config, ConfigError, config_from_dict
    cfg = Config()
    before = getattr(getattr(cfg, section), key)
    with pytest.raises(ConfigError) as set_err:
        setattr(getattr(cfg, section), key, value)
    with pytest.raises(ConfigError) as file_err:
        config_from_dict({section: {key: value}})
    assert str(set_err.value) in str(file_err.value)
    assert getattr(getattr(cfg, section), key) == before        # nothing half-set


def test_options_built_in_python_take_tuples_and_option_objects():
    from photoelastic.pipeline.config import Config, ConfigError, DetectOptions, LoadSpec
    cfg = Config(detect=DetectOptions(radius_min=10, radius_max=20))
    assert cfg.detect.radius_min == 10.0 and isinstance(cfg.detect.radius_min, float)
    cfg.run.roi = (0, 0, 50, 60)
    assert cfg.run.roi == [0.0, 0.0, 50.0, 60.0]
    cfg.output.outputs = ("disks", "contacts")
    assert cfg.output.outputs == ["disks", "contacts"]
    cfg.loads = [LoadSpec(x=1.0, y=2.0, fx=0.0, fy=1.0)]
    assert len(cfg.loads) == 1
    with pytest.raises(ConfigError, match="detect.radius_max"):
        DetectOptions(radius_max="big")
    with pytest.raises(ConfigError, match="detect"):
        cfg.detect = {"radius_min": "x"}
