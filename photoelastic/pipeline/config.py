"""Run configuration: dataclasses with documented defaults, TOML loading, validation.

Every option has a default, a one-line doc and (where it makes sense) a range or a
set of choices, declared next to the field with :func:`opt`. :func:`load_config`
rejects an unknown key, a wrong type or an out-of-range value with a
:class:`ConfigError` whose message names the offending key (``detect.radius_max``).
:func:`config_to_dict` gives the resolved configuration written with every run, and
:func:`reference` renders the documentation table used in the README.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union, cast, get_args, get_origin, get_type_hints

from photoelastic.pipeline import config_checked
from photoelastic.pipeline.config_checked import MAX_LIST, ConfigError, _Checked, _override
from photoelastic.score.matching import width_key

#: caps on a config file's size and on any string in it (on lists: config_checked.MAX_LIST):
#: a config of 250,000 loads took 52 s to check and never finished a frame
MAX_CONFIG_BYTES = 1_000_000
MAX_STRING = 4096


def opt(default: Any = dataclasses.MISSING, doc: str = "", *, lo: float | None = None,
        hi: float | None = None, factory: Any = dataclasses.MISSING):
    """A dataclass field with a doc string and an optional inclusive range."""
    meta = {"doc": doc, "lo": lo, "hi": hi}
    if factory is not dataclasses.MISSING:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------------

Channel = Literal["grey", "red", "green", "blue", "chroma", "colourdev", "backlight"]


@dataclass
class InputOptions(_Checked):
    layout: Literal["single", "channels", "paired"] = opt(
        "single", "how the particle and fringe signals are stored: one grey image with both; "
        "two channels of one colour image; or paired files")
    particle_channel: Channel = opt("red", "channel with the particle signal (layout = channels)")
    fringe_channel: Channel = opt("green", "channel with the fringe signal (layout = channels); "
                                  "colourdev = colour distance from the frame's unstressed "
                                  "colours, for white-light colour fringes (stress bright in "
                                  "either field; polarity picks the unstressed colours)")
    crosstalk: float = opt(0.0, "fraction of the particle channel subtracted from the fringe "
                           "channel (layout = channels)", lo=0.0, hi=1.0)
    particle_token: str = opt("_unpol", "paired layout: token in a particle-image file name")
    fringe_token: str = opt("_pol",
                            "paired layout: the token replacing it in the fringe image name")
    polarity: Literal["dark", "bright"] = opt(
        "dark", "polariscope: dark field (fringes bright on black) or bright field")
    px_per_mm: float | None = opt(None, "image scale, pixels per millimetre (enables mm radii "
                                  "and newtons)", lo=1e-6)
    max_pixels: int = opt(200_000_000, "largest image read, pixels (width x height): a larger "
                          "frame fails before decoding (a small file can claim gigabytes)", lo=1)
    loads_file: str | None = opt(None, "CSV of per-frame loads (a moving indenter): a column "
                                 "frame (a name or glob), then the [[loads]] keys (x, y, fx, fy; "
                                 "or x0, y0, x1, y1, f); rows added to [[loads]]")


@dataclass
class DetectOptions(_Checked):
    radius_min: float | None = opt(None, "smallest disk radius, px (or set radius_mm)", lo=2.0)
    radius_max: float | None = opt(None, "largest disk radius, px (or set radius_mm)", lo=2.0)
    radius_mm: list[float] | None = opt(None,
                                        "[min, max] disk radius in mm (needs input.px_per_mm)")
    radius_auto: bool = opt(True, "with no radius given: estimate the range from the run's first "
                            "frame, once, and use it for every frame (`photoelastic radius "
                            "FRAME` shows the estimate; docs/detection.md)")
    signal: Literal["auto", "particle", "fringe"] = opt(
        "auto", "image used to find disks: auto = the particle signal when the layout has one")
    polarity: Literal["auto", "bright", "dark"] = opt(
        "auto", "disks brighter or darker than the background in the detection image; auto "
        "decides per frame (giving it saves ~20 % of detection time)")
    refine: bool = opt(True, "sub-pixel edge refinement of centres and radii")
    min_quality: float = opt(0.3, "drop candidates whose edge quality is below this",
                             lo=0.0, hi=1.0)
    blur: float = opt(1.0, "optical blur of the disk rims (Gaussian sigma, px) the edge template "
                      "assumes; a wrong value biases touching disks (docs/detection.md)",
                      lo=0.0, hi=20.0)
    downscale: float = opt(1.0, "detect on the frame shrunk by this factor (throughput; "
                           "results in full-resolution px; 0.5: centre error ~0.09 px instead "
                           "of ~0.05, docs/benchmarks.md)", lo=0.05, hi=1.0)
    blur_auto: bool = opt(False, "measure the rim blur per frame instead (used when within "
                          "0.67-1.5 x the template; off by default: real rims are often not "
                          "blurred steps)")
    pixel_fit: Literal["auto", "on", "off"] = opt(
        "auto", "last refinement: a blurred-disk model fitted to every rim pixel (touching "
        "rims added, clipping modelled); auto = when the noise is >= 0.12 of the rim "
        "contrast (20 % noise: centre error 0.22 -> 0.15 px, ~2x the detection time; "
        "docs/detection.md)")
    rim: bool = opt(True, "move the radii to the physical edge: an optical rim common to the "
                    "frame fitted on the mean profile of the free rims, then the touching pairs' "
                    "gap (touching disks show none; off for disks held apart at one common gap; "
                    "docs/detection.md)")


@dataclass
class WallOptions(_Checked):
    mode: Literal["none", "config", "detect"] = opt(
        "none", "walls: none; the lines given here; or found in the image")
    left: float | None = opt(None, "x of the left wall's inner face, px")
    right: float | None = opt(None, "x of the right wall's inner face, px")
    top: float | None = opt(None, "y of the top wall's inner face, px")
    bottom: float | None = opt(None, "y of the bottom wall's inner face, px")


@dataclass
class ContactOptions(_Checked):
    gap_tol: float = opt(0.03, "least reach of the contact candidates beyond the touching gap, "
                         "in mean disk diameters (from a zero gap with calibrate_gap = false)",
                         lo=0.0, hi=0.5)
    calibrate_gap: bool = opt(True, "measure the touching gap from the frame's neighbour-gap "
                              "distribution, so a radius bias common to the frame (optical rims) "
                              "does not cost contacts; recorded in frame.json (docs/contacts.md)")
    validate: bool = opt(True, "keep only contacts confirmed by the photoelastic signal")
    threshold: float = opt(1.0, "validation threshold: fringe brightness of a small spot just "
                           "inside both disks at the contact above the frame's unloaded level, in "
                           "fifths of the frame's fringe range (scale-free; see docs/contacts.md)",
                           lo=0.0)
    faint_touches: bool = opt(True, "also accept faint touches between loaded disks above the "
                              "noise (the second validation level, docs/contacts.md)")
    touch_threshold: float = opt(1.0, "level of a faint touch: spot contrast in noise sigmas",
                                 lo=0.0)
    touch_gap: float = opt(0.005, "largest surface gap of a faint touch, in mean disk diameters "
                           "(absorbs the detector's errors on touching disks)", lo=0.0, hi=0.5)
    press_gap: float = opt(0.02, "overlap (mean disk diameters) beyond which a detected disk pair "
                           "is pressed: valid when its spots stand touch_threshold noise sigmas "
                           "above the unloaded level, loaded neighbours or not (0 = off; off "
                           "too with faint_touches = false; docs/contacts.md)", lo=0.0, hi=0.5)
    inset: float = opt(0.0, "px: validation spots clear each disk's detected rim by this much "
                       "(and grow by it), for frames whose disks show an optical rim or whose "
                       "detected radii run short (docs/contacts.md; 0 = at the contact)",
                       lo=0.0, hi=20.0)
    gap_dip: float = opt(0.5, "a disk pair whose light between the rims falls more than this "
                         "fraction of the way to the background shows a gap: not a contact, "
                         "whatever its spots (read on the detection image; 0 = off; "
                         "docs/contacts.md)", lo=0.0, hi=1.0)
    force_fit: bool = opt(False, "third validation level: fit every candidate's force to the "
                          "whole fringe pattern of each disk with a candidate still not valid, "
                          "and accept candidates whose force the fit needs (for noisy frames; "
                          "~0.1 s per fitted disk; docs/contacts.md)")
    fit_threshold: float = opt(9.0, "force-fit evidence level: drop of the fit's residual when the "
                               "candidate's force is freed, in the disk's residual variance, on "
                               "each of its disks")
    fit_blur: float = opt(1.0, "px: Gaussian blur (PSF sigma) of the force fit's model",
                          lo=0.0, hi=10.0)
    fit_cap: float = opt(1.5, "px: contact width of the force fit's model (caps the 1/rho stress "
                         "singularity)", lo=0.1, hi=20.0)
    fit_radius: float = opt(32.0, "px: disks larger than this are force-fitted on a block-"
                            "averaged image (14 on 20-28 px disks: ~4.6x faster, F1 at 20 % "
                            "noise 0.976 instead of 0.979; docs/contacts.md)", lo=4.0, hi=1000.0)


@dataclass
class FabricOptions(_Checked):
    loop_centre: Literal["vertex", "centroid"] = opt(
        "vertex", "loop centre: mean of the loop's contact points, or polygon area centroid")
    degenerate_tol: float = opt(1e-3, "|P| below this fraction of the grain's quadron area "
                                "(px^2; of the field's scale for trace.field = 'smooth') is "
                                "degenerate", lo=0.0)
    smooth: float = opt(2.0, "kernel width of the smoothed P field that trace.field = "
                        "'smooth' traces through, in disk diameters (unused in grain mode)",
                        lo=0.05)
    contacts: Literal["valid", "all"] = opt(
        "valid", "contacts that build the loops: those confirmed by the photoelastic signal, or "
        "every geometric candidate (for scenes whose weak contacts show no fringes; "
        "docs/benchmarks.md)")


@dataclass
class LoadSpec(_Checked):
    x: float | None = opt(None, "load point x, px (a point load; x0..y1 instead for a line load)")
    y: float | None = opt(None, "load point y, px")
    x0: float | None = opt(None, "line load (a bar, an intruder's face): the pressing edge's "
                           "first end x, px; it acts on every disk the edge touches")
    y0: float | None = opt(None, "line load: first end y, px")
    x1: float | None = opt(None, "line load: second end x, px")
    y1: float | None = opt(None, "line load: second end y, px")
    fx: float | None = opt(None, "force x component (N or arbitrary units); a line load: its "
                           "direction (default: the edge's normal into the pressed disks)")
    fy: float | None = opt(None, "force y component")
    f: float | None = opt(None, "force magnitude with along = 'inward'; a line load's total "
                          "(default the length of (fx, fy), else 1)", lo=1e-12)
    along: Literal["vector", "inward"] | None = opt(
        None, "'inward': force of unit size along the normal into the packing at the point")
    split: Literal["photo", "equal"] = opt(
        "photo", "a line load's total among the pressed disks: by their photoelastic force "
        "(calibrated force, else r sqrt(G^2)), or equally")
    frames: list[str] | None = opt(None, "the frames this load acts on: frame names or glob "
                                   "patterns of them (a moving indenter: one entry per frame, "
                                   "frames = [\"frame_150\"]); unset: every frame")


@dataclass
class TraceOptions(_Checked):
    field: Literal["grain", "smooth"] = opt("grain", "trace through per-grain P or the smoothed "
                                            "field")
    elliptic: Literal["stop", "straight"] = opt(
        "straight", "at an elliptic grain: stop, or continue straight and flag the crossing")
    max_steps: int = opt(400, "largest number of events per branch (grain crossings in grain "
                         "mode, RK4 steps in field mode)", lo=1)
    step: float = opt(0.25, "RK4 step for the smoothed field, disk diameters (grain mode is "
                      "exact and has no step)", lo=1e-3, hi=2.0)


@dataclass
class PhotoOptions(_Checked):
    stencil: Literal["central4", "sobel"] = opt("central4", "G^2 stencil")
    rim: float = opt(0.1, "fraction of the radius excluded at the disk rim for disk G^2",
                     lo=0.0, hi=0.9)
    f_sigma: float | None = opt(None, "material fringe constant, N/m (enables newtons)", lo=1e-9)
    blur_sigma: float = opt(1.0, "camera blur (PSF sigma, px) assumed by the force calibration",
                            lo=0.0, hi=10.0)
    i0: float | None = opt(None, "fringe amplitude I0 of I = I0 sin^2(...), in image units; "
                           "default: estimated per frame from the disks' intensity spread",
                           lo=1e-6, hi=10.0)
    reference: str | None = opt(None, "unloaded reference frame for loaded-minus-unloaded G^2")
    smooth: float = opt(0.0, "Gaussian smoothing (sigma, px) of the fringe image before "
                          "G^2: on high-resolution frames, where pixel-scale texture and JPEG "
                          "noise outweigh the fringes' gradients (docs/photo_and_chains.md); "
                          "the force calibration and the noise floor include it", lo=0.0,
                          hi=50.0)


@dataclass
class ChainOptions(_Checked):
    method: Literal["network", "ridge"] = opt("network", "strong network + Peters rules, or "
                                              "image ridges")
    k: float = opt(0.0, "strong-network threshold: G^2 > mean + k std", lo=-3.0, hi=10.0)
    cone_deg: float = opt(60.0, "largest turn of a new link from the chain's direction, "
                          "degrees (Peters: 45 with memory 1)", lo=0.0, hi=180.0)
    memory: int = opt(3, "links that set the chain's current direction (a jammed packing's "
                      "chains zigzag at the grain scale; Peters: 1)", lo=1, hi=20)
    strength: Literal["g2", "force"] = opt(
        "force", "rank candidate neighbours by calibrated force (G^2 r^2 without a "
        "calibration) or by disk G^2 (Peters)")
    select: Literal["strongest", "aligned"] = opt(
        "strongest", "among admissible neighbours take the strongest, or the best aligned")
    min_ratio: float = opt(0.4, "once a chain has min_grains grains, admit a neighbour only if "
                           "it carries at least this fraction of the chain's median strength "
                           "(a chain's force decays as it spreads: docs/photo_and_chains.md; "
                           "0: none)", lo=0.0, hi=1.0)
    stop_at_walls: bool = opt(True, "end a chain at a grain whose wall contact lies ahead")
    min_grains: int = opt(3, "shortest chain kept, grains", lo=2)
    straddle_deg: float = opt(10.0, "a first link within this angle of the load direction may "
                              "start either branch (a chain straight on from the load)",
                              lo=0.0, hi=89.9)
    branch_ratio: float = opt(0.5, "drop a load's branch whose median strength is below this "
                              "fraction of its other branch's (the load's spill beside a "
                              "chain; 0 keeps both)", lo=0.0, hi=1.0)
    tie_ratio: float = opt(0.9, "neighbours within this fraction of the strongest count as "
                           "equally strong and the straightest of them continues the chain "
                           "(5 % image noise leaves ~3 % error per disk; 1: strongest only)",
                           lo=0.0, hi=1.0)
    without_load: Literal["network", "none"] = opt(
        "network", "a frame without a load point on a grain: every quasi-linear chain of the "
        "strong network (chains.network_chains; load -1, no branch; whatever the method), "
        "or no chains")


@dataclass
class ForceOptions(_Checked):
    cap: float = opt(1.5, "contact half-width capping the Flamant 1/rho singularity of the "
                     "force model, px", lo=0.0)
    mu: float = opt(1.0, "Coulomb bound of the fitted tangential forces: abs(ft) <= mu fn",
                    lo=0.0, hi=10.0)
    rim: float = opt(2.0, "px left out inside each disk's edge (its blur and rim)", lo=0.0)
    radius: float = opt(32.0, "disks larger than this (px) are fitted on a block-averaged "
                        "image (faster; fringes stay resolved)", lo=4.0)
    restarts: int = opt(2, "random restarts of each disk's fit (the sin^2 model has local "
                        "minima)", lo=0, hi=50)
    iters: int = opt(12, "Levenberg-Marquardt iterations per fit stage", lo=1, hi=500)
    consistency: int = opt(0, "passes that refit each disk out of balance (> 25 %) from its "
                           "neighbours' estimates of their shared contacts", lo=0, hi=10)
    rng: int = opt(0, "seed of the restarts", lo=0)
    residual: bool = opt(False, "also write residual.png: each disk's fringe image minus its "
                         "fitted force model (white 0, red above, blue below the model)")


@dataclass
class ScoreOptions(_Checked):
    widths: list[float] = opt(factory=lambda: [0.5, 1.0], doc="buffer widths, disk diameters")
    n_walks: int = opt(50, "random walks averaged for the random-walk null", lo=1)
    rng: int = opt(0, "seed of the null predictors", lo=0)


#: what a run writes by default: every output but the forces, whose fit costs ~15 ms of one
#: core per disk (a 1000-disk frame: ~15 s; docs/forces.md) where the rest takes about a second
DEFAULT_OUTPUTS: tuple[str, ...] = ("disks", "contacts", "fabric", "curves", "chains", "score",
                                    "overlay")


@dataclass
class OutputOptions(_Checked):
    outputs: list[str] = opt(factory=lambda: list(DEFAULT_OUTPUTS), doc="what to write: a list "
                             "of disks, contacts, fabric, curves, chains, forces, score, "
                             "overlay, or all; forces (~15 ms per disk) only when asked for")
    table_format: Literal["csv", "parquet"] = opt("csv", "table format (parquet needs pyarrow)")
    overlay_background: Literal["mix", "particle", "fringe"] = opt(
        "fringe", "picture under the overlay: the fringe signal (the chains checked against "
        "the fringes), the particle signal, or their mean (mix)")


@dataclass
class RunOptions(_Checked):
    jobs: int = opt(1, "worker processes", lo=1, hi=1024)
    roi: list[float] | None = opt(None, "[x0, y0, x1, y1] region of interest, px")
    series: bool = opt(False, "time series: frames run in order, each seeded by the previous "
                       "frame's disks, with persistent track ids (runs one frame at a time)")
    max_displacement: float = opt(0.5, "time series: largest disk displacement between frames "
                                  "for linking, in disk radii", lo=0.0)


@dataclass
class Config(_Checked):
    """Every option of a run, one options object per section (docs/config.md); values set
    from Python are checked as the TOML loader checks a file's."""

    input: InputOptions = field(default_factory=InputOptions)
    detect: DetectOptions = field(default_factory=DetectOptions)
    walls: WallOptions = field(default_factory=WallOptions)
    contacts: ContactOptions = field(default_factory=ContactOptions)
    fabric: FabricOptions = field(default_factory=FabricOptions)
    loads: list[LoadSpec] = field(default_factory=list)
    trace: TraceOptions = field(default_factory=TraceOptions)
    photo: PhotoOptions = field(default_factory=PhotoOptions)
    chains: ChainOptions = field(default_factory=ChainOptions)
    forces: ForceOptions = field(default_factory=ForceOptions)
    score: ScoreOptions = field(default_factory=ScoreOptions)
    output: OutputOptions = field(default_factory=OutputOptions)
    run: RunOptions = field(default_factory=RunOptions)


# --------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------

def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp))
    if origin is list:
        (inner,) = get_args(tp)
        return f"list of {_type_name(inner)}"
    if tp is type(None):
        return "none"
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, key: str, meta: dict) -> Any:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, key, meta)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[-1] if errors else ConfigError(f"{key}: expected {_type_name(tp)}")
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{key}: {value!r} is not {_type_name(tp)}")
        return value
    if origin is list:
        (inner,) = get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"{key}: expected {_type_name(tp)}, got {type(value).__name__}")
        if len(value) > MAX_LIST:
            raise ConfigError(f"{key}: {len(value)} entries, more than the limit {MAX_LIST}")
        return [_coerce(v, inner, f"{key}[{n}]", meta) for n, v in enumerate(value)]
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return _build(cast(type, tp), value, key)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        _check_range(value, key, meta)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: {value!r} is not allowed (a finite number is needed)")
        _check_range(value, key, meta)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        if len(value) > MAX_STRING:
            raise ConfigError(f"{key}: a string of {len(value)} characters, longer than the "
                              f"limit {MAX_STRING}")
        return value
    raise ConfigError(f"{key}: unsupported option type {tp!r}")  # pragma: no cover


def _check_range(value: float, key: str, meta: dict) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and value < lo:
        raise ConfigError(f"{key}: {value!r} is below the minimum {lo!r}")
    if hi is not None and value > hi:
        raise ConfigError(f"{key}: {value!r} is above the maximum {hi!r}")


#: keys renamed to the stage parameter they set: an old file gets the new name in one line
RENAMED = {"score.null_walks": "score.n_walks", "score.seed": "score.rng"}


def _build(cls: type, data: dict, prefix: str) -> Any:
    # every bad key and value of the file is named at once, one line each (a file with
    # three mistakes took three runs to fix); cross-field rules only on well-typed fields
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    errors: list[str] = []
    for k in data:
        if k not in fields:
            where = f"{prefix}.{k}" if prefix else k
            if where in RENAMED:
                errors.append(f"{where}: renamed to {RENAMED[where]} (the parameter it sets)")
                continue
            known = ", ".join(sorted(fields))
            errors.append(f"{where}: unknown key (known: {known})")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        try:
            if name in data:
                kwargs[name] = _coerce(data[name], hints[name], key, dict(f.metadata))
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key}: required key is missing")
        except ConfigError as exc:
            errors.extend(str(exc).splitlines())
    if errors:
        raise ConfigError("\n".join(errors))
    obj = cls(**kwargs)
    _check_object(obj, prefix)
    return obj


def _check_object(obj: Any, prefix: str) -> None:
    """Cross-field rules that single fields cannot express."""
    p = (prefix + ".") if prefix else ""
    if isinstance(obj, DetectOptions):
        if (obj.radius_min is not None and obj.radius_max is not None
                and obj.radius_min > obj.radius_max):
            raise ConfigError(f"{p}radius_min: {obj.radius_min} exceeds radius_max "
                              f"{obj.radius_max}")
        if obj.radius_mm is not None and (len(obj.radius_mm) != 2 or not
                                          0 < obj.radius_mm[0] <= obj.radius_mm[1]):
            raise ConfigError(f"{p}radius_mm: expected [min, max] with 0 < min <= max")
    if isinstance(obj, LoadSpec):
        has_vec = obj.fx is not None or obj.fy is not None
        seg = [k for k in ("x0", "y0", "x1", "y1") if getattr(obj, k) is not None]
        point = [k for k in ("x", "y") if getattr(obj, k) is not None]
        if seg and point:
            raise ConfigError(f"{p}x: give x, y (a point load) or x0, y0, x1, y1 (a line "
                              "load), not both")
        if seg:
            if len(seg) < 4:
                missing = [k for k in ("x0", "y0", "x1", "y1") if k not in seg]
                raise ConfigError(f"{p}{missing[0]}: a line load needs x0, y0, x1 and y1")
            if (obj.x0, obj.y0) == (obj.x1, obj.y1):
                raise ConfigError(f"{p}x1: the line load's ends coincide")
            if obj.along == "inward" and has_vec:
                raise ConfigError(f"{p}along: 'inward' excludes fx/fy")
            if has_vec and (obj.fx or 0.0) == 0 and (obj.fy or 0.0) == 0:
                raise ConfigError(f"{p}fx: (fx, fy) = (0, 0) is not a direction")
            return
        if len(point) < 2:
            missing = [k for k in ("x", "y") if k not in point]
            raise ConfigError(f"{p}{missing[0]}: a load needs x and y (a point) or x0, y0, "
                              "x1, y1 (a line load)")
        if obj.along == "inward" and has_vec:
            raise ConfigError(f"{p}along: 'inward' excludes fx/fy")
        if obj.along in (None, "vector") and (obj.fx is None or obj.fy is None):
            raise ConfigError(f"{p}fx: a load needs fx and fy, or along = 'inward'")
        if has_vec and (obj.fx or 0.0) == 0 and (obj.fy or 0.0) == 0:
            raise ConfigError(f"{p}fx: (fx, fy) = (0, 0): a load needs a nonzero force")
    if isinstance(obj, WallOptions):
        for a, b in (("left", "right"), ("top", "bottom")):
            va, vb = getattr(obj, a), getattr(obj, b)
            if va is not None and vb is not None and va >= vb:
                raise ConfigError(f"{p}{a}: {va} is not {'left' if a == 'left' else 'above'} "
                                  f"of {b} {vb} (inner faces, px)")
    if isinstance(obj, RunOptions) and obj.roi is not None:
        if len(obj.roi) != 4 or obj.roi[0] >= obj.roi[2] or obj.roi[1] >= obj.roi[3]:
            raise ConfigError(f"{p}roi: expected [x0, y0, x1, y1] with x0 < x1 and y0 < y1")
    if isinstance(obj, OutputOptions):
        if not obj.outputs:
            raise ConfigError(f"{p}outputs: empty: nothing would be written (use \"all\" or "
                              f"names from {', '.join(OUTPUT_NAMES)})")
        bad = [o for o in obj.outputs if o not in OUTPUT_NAMES]
        if bad:
            raise ConfigError(f"{p}outputs: unknown output {bad[0]!r} (known: "
                              f"{', '.join(OUTPUT_NAMES)})")
    if isinstance(obj, ScoreOptions) and (not obj.widths or any(w <= 0 for w in obj.widths)):
        raise ConfigError(f"{p}widths: one or more buffer widths are needed, all positive")
    if isinstance(obj, InputOptions) and obj.layout == "paired" and (
            not obj.particle_token or not obj.fringe_token
            or obj.particle_token == obj.fringe_token):
        raise ConfigError(f"{p}particle_token: the paired layout needs two different non-empty "
                          f"tokens, got particle_token={obj.particle_token!r}, "
                          f"fringe_token={obj.fringe_token!r}")
    if isinstance(obj, ScoreOptions):
        keys = [width_key(w) for w in obj.widths]
        if len(set(keys)) < len(keys):
            raise ConfigError(f"{p}widths: {list(obj.widths)} give the same score key twice "
                              f"({keys})")


OUTPUT_NAMES = ("all", "disks", "contacts", "fabric", "curves", "chains", "forces", "score",
                "overlay")



def config_from_dict(data: dict, *, source: str = "config") -> Config:
    """Validate a plain dict (as parsed from TOML) into a :class:`Config`."""
    try:
        return _build(Config, data, "")
    except ConfigError as exc:
        raise ConfigError("\n".join(f"{source}: {line}" for line in str(exc).splitlines())
                          ) from None


def load_config(path: str | Path | None, *, overrides: Sequence[str] = ()) -> Config:
    """Read and validate a TOML config file (``None``: the defaults), with ``overrides``
    ("section.key=value", the value a TOML literal or a bare word; the CLI's ``--set``)
    applied before validation, so they are checked like the file."""
    if path is None:
        data: dict = {}
        source = "--set" if overrides else "config"
    else:
        data = _read_toml(Path(path))
        source = f"{path} with --set" if overrides else str(path)
    for item in overrides:
        sec, key, value = _override(item)
        if not isinstance(data.setdefault(sec, {}), dict):
            raise ConfigError(f"--set {item!r}: [{sec}] is not a section of keys")
        data[sec][key] = value
    return config_from_dict(data, source=source)


def _read_toml(path: Path) -> dict:
    try:
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise ConfigError(f"{path}: {path.stat().st_size} bytes, larger than a config can "
                              f"be ({MAX_CONFIG_BYTES})")
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def config_to_dict(cfg: Config) -> dict:
    """The resolved configuration as plain data (JSON-ready; None kept as null)."""
    return dataclasses.asdict(cfg)


__all__ = [n for n in dir() if n[0].isupper() or n in {
    "load_config", "config_from_dict", "config_to_dict", "opt"}]
del typing


# options set from Python are checked by the loader's own coercion (config_checked)
config_checked.COERCE = _coerce
