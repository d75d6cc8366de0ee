"""A config key is the parameter it sets, with its default stated once.

Every key of a stage's config section is a keyword of that stage's function with the same
default, or is listed in ADAPTED with what the adapter in ``pipeline/stages.py`` does with it
instead (a radius range assembled from two keys, a switch that turns a parameter off, ...).
"""

from __future__ import annotations

import dataclasses
import inspect
import re

import pytest

import photoelastic as pe
from photoelastic import chains, contacts, detect, output, photo, score, theory
from photoelastic.pipeline.config import RENAMED, Config, ConfigError, config_from_dict

#: config section -> the functions its keys are keywords of
SECTION_FUNCS = {
    "input": (pe.load_frame, pe.list_frames),
    "detect": (detect.disks,),
    "walls": (detect.walls_from_options,),
    "contacts": (contacts.find_contacts,),
    "fabric": (theory.fabric_tensors, theory.trace),
    "trace": (theory.trace,),
    "photo": (photo.disk_columns, photo.contact_columns, photo.calibrate, photo.g2_map),
    "chains": (chains.observed_chains, chains.network_chains, chains.ridge_chains),
    "score": (score.score_frame,),
    "output": (output.draw_overlay,),
}

#: keys that are not a same-named keyword, and what the stage adapter does with them
ADAPTED = {
    "input.px_per_mm": "the pixel scale: radius_mm to px, calibration, the overlay's scale bar",
    "input.loads_file": "rows added to [[loads]] (pipeline.loads_file.file_loads)",
    "detect.radius_min": "with radius_max: detect.disks(radius_range=(min, max))",
    "detect.radius_max": "with radius_min: detect.disks(radius_range=(min, max))",
    "detect.radius_mm": "radius_range in mm, times input.px_per_mm",
    "detect.radius_auto": "the run estimates radius_min/max (pipeline.radius.resolve_radius)",
    "detect.signal": "which image detection runs on (pipeline.radius.detection_image)",
    "detect.blur_auto": "detect.disks(blur='auto') instead of blur",
    "contacts.faint_touches": "False: find_contacts(touch_threshold=None)",
    "contacts.calibrate_gap": "True: find_contacts(gap_tol=contacts.calibrate_gap(..., "
                              "margin=gap_tol)), else contacts.fixed_gap; kept for frame.json",
    "fabric.contacts": "which contacts the network uses: 'valid' ones or 'all'",
    "fabric.smooth": "theory.trace(smooth_width=...) in field mode",
    "photo.f_sigma": "None: no force calibration; else photo.calibrate(f_sigma=...)",
    "photo.i0": "None: photo.fringe_amplitude of the frame, passed as disk_columns(i0=)",
    "photo.reference": "an unloaded frame: photo.reference_difference instead of g2_map",
    "chains.method": "'network': observed_chains; 'ridge': ridge_chains",
    "chains.without_load": "'network': network_chains when the frame has no load point",
    "output.outputs": "what analyse_frame runs and process_frame writes",
    "output.table_format": "the sink's table format (csv or parquet)",
    "output.overlay_background": "output.draw_overlay(background=...)",
}


def _keys():
    cfg = Config()
    for section in SECTION_FUNCS:
        for f in dataclasses.fields(getattr(cfg, section)):
            yield f"{section}.{f.name}", getattr(getattr(cfg, section), f.name)


#: (function, keyword) whose default differs from the key's on purpose, and why; the
#: pipeline does not pass the key to it
PINNED = {
    ("network_chains", "cone_deg"): "overview chains (no load) keep Peters' 45 deg",
    ("network_chains", "memory"): "overview chains (no load) keep Peters' last link",
}


@pytest.mark.parametrize("key,value", list(_keys()))
def test_a_key_is_its_stages_keyword_with_the_same_default(key, value):
    section, name = key.split(".")
    params = [inspect.signature(fn).parameters.get(name) for fn in SECTION_FUNCS[section]
              if (fn.__name__, name) not in PINNED]
    params = [p for p in params if p is not None]
    if key in ADAPTED:
        # an adapted key must not shadow a keyword of the same name with another meaning
        assert not params or key in ("fabric.contacts", "photo.f_sigma", "photo.i0"), key
        return
    assert params, f"{key}: no stage keyword {name!r} and not in ADAPTED"
    for p in params:
        if p.default is inspect.Parameter.empty:
            continue    # the config states the default once: the function requires it
        want = tuple(value) if isinstance(value, list) else value
        assert p.default == want, f"{key}: config {value!r}, {p.name}={p.default!r}"


def test_adapted_keys_exist():
    assert set(ADAPTED) <= {k for k, _ in _keys()}


@pytest.mark.parametrize("old,new", sorted(RENAMED.items()))
def test_a_renamed_key_is_named_with_its_new_name(old, new):
    section, name = old.split(".")
    with pytest.raises(ConfigError, match=rf"(^|: ){re.escape(old)}: renamed to {re.escape(new)} "):
        config_from_dict({section: {name: 1}})
