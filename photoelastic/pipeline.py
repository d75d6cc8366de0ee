"""Per-frame stage graph: which stages a request and a frame need, and running them.

``plan`` turns the requested outputs into the set of stages to run (each stage pulls
in what it depends on); ``process_frame`` runs that plan on one frame, writes the
frame's outputs atomically through a sink, and returns the frame's summary row. A
stage that fails marks the frame failed with a one-line error naming the stage;
what was already written stays. Stages that a frame cannot use (no load point, no
fringe signal...) are skipped with the reason recorded in ``frame.json``.

The science lives in the stage modules; this module only wires them.
"""

from __future__ import annotations

import contextvars
import dataclasses
import functools
import hashlib
import logging
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import __version__, schema
from .config import Config, config_to_dict
from .sinks import FolderSink

log = logging.getLogger(__name__)

# stage -> stages it needs (order of this dict is the execution order)
STAGES: dict[str, tuple[str, ...]] = {
    "detect": (),
    "walls": ("detect",),
    "contacts": ("detect", "walls"),
    "photo": ("detect", "contacts"),
    "fabric": ("detect", "contacts", "walls"),
    "loads": ("detect", "contacts", "walls"),
    "trace": ("fabric", "loads"),
    "chains": ("photo", "loads"),
    "score": ("trace", "chains"),
    "overlay": (),
}

# dependencies a stage runs without when they were skipped (it is planned after them and
# uses what they give when they ran): chains without a load are the strong network's chains
SOFT_DEPS: dict[str, tuple[str, ...]] = {"chains": ("loads",)}

# requested output -> the stage that produces it
OUTPUT_STAGE = {
    "disks": "detect",
    "contacts": "contacts",
    "fabric": "fabric",
    "curves": "trace",
    "chains": "chains",
    "score": "score",
    "overlay": "overlay",
}
ALL_OUTPUTS = tuple(OUTPUT_STAGE)


def expand_outputs(outputs: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Requested outputs with 'all' expanded, in canonical order."""
    req = set(outputs)
    if "all" in req:
        return ALL_OUTPUTS
    return tuple(o for o in ALL_OUTPUTS if o in req)


def plan(outputs: list[str] | tuple[str, ...]) -> list[str]:
    """Stages needed for the requested outputs, in execution order.

    >>> plan(["disks", "contacts"])
    ['detect', 'walls', 'contacts']
    """
    need: set[str] = set()

    def add(stage: str) -> None:
        if stage in need:
            return
        need.add(stage)
        for dep in STAGES[stage]:
            add(dep)

    for out in expand_outputs(outputs):
        add(OUTPUT_STAGE[out])
    return [s for s in STAGES if s in need]


# ---------------------------------------------------------------------------------
# resume keys
# ---------------------------------------------------------------------------------

def _config_for_key(cfg: Config) -> dict:
    d = config_to_dict(cfg)
    d.pop("run", None)           # jobs and scheduling never change a frame's result
    d.get("output", {}).pop("outputs", None)  # outputs are checked separately
    roi = cfg.run.roi
    d["roi"] = roi
    d["series"] = cfg.run.series
    if cfg.run.series:
        # the tracker's reach sets the track ids written to disks.csv
        d["max_displacement"] = cfg.run.max_displacement
    return d


def _hash_inputs(h, ref) -> None:
    for p in (ref.path, getattr(ref, "pair", None)):
        if p is None:
            continue
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    h.update(f"page={ref.page}".encode())


def input_hash(ref) -> str:
    """Content hash of the frame's input file(s) and page."""
    h = hashlib.blake2b(digest_size=16)
    _hash_inputs(h, ref)
    return h.hexdigest()


def frame_key(ref, cfg: Config) -> str:
    """Content hash of the frame's input file(s), the config and the package version."""
    h = hashlib.blake2b(digest_size=16)
    _hash_inputs(h, ref)
    from .sinks import dumps_json
    h.update(dumps_json(_config_for_key(cfg)).encode())
    h.update(__version__.encode())
    return h.hexdigest()


# ---------------------------------------------------------------------------------
# the stages, each a thin call into its module
# ---------------------------------------------------------------------------------

#: the name of the frame being processed (None between frames): FrameNameFilter reads it
_FRAME: contextvars.ContextVar[str | None] = contextvars.ContextVar("photoelastic_frame",
                                                                    default=None)


class FrameNameFilter(logging.Filter):
    """A filter for console handlers: prefixes what is logged while a frame is processed
    with ``[frame name]``, so a warning in a run of many frames says which one it is about.
    The CLI (and the runner's worker processes) put it on their handlers."""

    def filter(self, record: logging.LogRecord) -> bool:
        name = _FRAME.get()
        if name is not None and not getattr(record, "_pe_frame", False):
            record.msg = f"[{name}] {record.msg}"
            record._pe_frame = True
        return True


class _Collect(logging.Handler):
    """The warnings of one frame, for its frame.json."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        # on the "photoelastic" logger, so it sees records before the console's
        # FrameNameFilter (on the root's handlers) prefixes them
        self.messages.append(f"{record.name}: {' '.join(record.getMessage().split())}")


class Skip(Exception):
    """A stage the frame does not allow; the message is the reason."""


@dataclasses.dataclass
class FrameState:
    frame: Any
    cfg: Config
    prior: pd.DataFrame | None = None
    disks: pd.DataFrame | None = None
    walls: list | None = None
    contacts: pd.DataFrame | None = None
    g2map: np.ndarray | None = None
    network: Any = None
    fabric_contacts: pd.DataFrame | None = None
    fabric: pd.DataFrame | None = None
    phase: dict | None = None
    loads: pd.DataFrame | None = None
    curves: pd.DataFrame | None = None
    chains: pd.DataFrame | None = None
    score: dict | None = None
    overlay: np.ndarray | None = None
    calibration: Any = None


def radius_range(cfg: Config) -> tuple[float, float] | None:
    d = cfg.detect
    if d.radius_mm is not None:
        if cfg.input.px_per_mm is None:
            raise ValueError("detect.radius_mm needs input.px_per_mm")
        return (d.radius_mm[0] * cfg.input.px_per_mm, d.radius_mm[1] * cfg.input.px_per_mm)
    if d.radius_min is not None or d.radius_max is not None:
        lo = d.radius_min if d.radius_min is not None else 0.5 * d.radius_max
        hi = d.radius_max if d.radius_max is not None else 2.0 * d.radius_min
        return (float(lo), float(hi))
    return None


#: frames tried in turn by resolve_radius when the first ones cannot be read
RADIUS_TRIES = 3


def estimate_radius(ref, cfg: Config) -> dict:
    """:func:`photoelastic.radius.estimate_radius_range` on the detection image of the frame
    ``ref`` (inside ``run.roi`` when set), with the configured input and detection polarity."""
    from .detect import roi_bounds
    from .frames import load_frame
    from .radius import estimate_radius_range
    frame = load_frame(ref, **dataclasses.asdict(cfg.input))
    img = detection_image(FrameState(frame=frame, cfg=cfg))
    if cfg.run.roi is not None:
        box = roi_bounds(cfg.run.roi, img.shape)
        x0, y0, x1, y1 = box if box else (0, 0, 0, 0)
        img = img[y0:y1, x0:x1]
    return estimate_radius_range(img, polarity=cfg.detect.polarity)


def _same_source(previous: dict, refs) -> bool:
    """Whether ``previous`` (see :func:`resolve_radius`) was estimated on one of the frames
    ``refs`` would try, with the same content."""
    for ref in refs[:RADIUS_TRIES]:
        if str(ref.path) == previous.get("frame") and ref.page == previous.get("page"):
            try:
                return input_hash(ref) == previous.get("hash")
            except OSError:
                return False
    return False


def resolve_radius(cfg: Config, refs, previous: dict | None = None
                   ) -> tuple[Config, dict | None]:
    """The radius range of a run: ``(cfg, None)`` when ``cfg`` gives one; else
    (``detect.radius_auto``) a copy with ``radius_min/max`` set, and where they came from
    (``{"radius_min", "radius_max", "frame", "page", "hash"}``, recorded in run.json).
    ``previous``: that record of an earlier run of the same output folder, reused (so that
    resumed frames keep their keys) when it was estimated on a frame this run would try,
    unchanged; else the range is estimated on the first readable frame of ``refs`` (of the
    first ``RADIUS_TRIES``). Raises ValueError naming the frames when none can be read or
    nothing disk-like is found."""
    if radius_range(cfg) is not None or not cfg.detect.radius_auto or not refs:
        return cfg, None
    if previous is not None and _same_source(previous, refs):
        rmin, rmax = float(previous["radius_min"]), float(previous["radius_max"])
        source = dict(previous)
        log.info("detect.radius_auto: radius range %.1f-%.1f px of the earlier run reused",
                 rmin, rmax)
    else:
        from .frames import FrameError
        est, ref, tried = None, None, refs[:RADIUS_TRIES]
        for ref in tried:  # a bad file is also named by its own frame later
            try:
                est = estimate_radius(ref, cfg)
                break
            except FrameError as exc:
                log.warning("detect.radius_auto: %s", exc)
        if est is None:
            names = ", ".join(r.name for r in tried)
            raise ValueError(f"detect.radius_auto: no frame could be read to estimate the "
                             f"radius from ({names}); set detect.radius_min and radius_max")
        if est["radius_min"] is None:
            raise ValueError(f"detect.radius_auto: no disks found in {ref.name} to estimate "
                             f"the radius from; set detect.radius_min and radius_max")
        log.info("detect.radius_auto: radius range %.1f-%.1f px estimated on %s (%d disks, "
                 "median %.1f px)", est["radius_min"], est["radius_max"], ref.name, est["n"],
                 est["median"])
        rmin, rmax = round(est["radius_min"], 2), round(est["radius_max"], 2)
        source = {"radius_min": rmin, "radius_max": rmax, "frame": str(ref.path),
                  "page": ref.page, "hash": input_hash(ref)}
    detect_opts = dataclasses.replace(cfg.detect, radius_min=rmin, radius_max=rmax)
    return dataclasses.replace(cfg, detect=detect_opts), source


def detection_image(st: FrameState) -> np.ndarray:
    sig = st.cfg.detect.signal
    if sig == "auto":
        sig = "fringe" if st.cfg.input.layout == "single" else "particle"
    return st.frame.fringe if sig == "fringe" else st.frame.particle


#: DataFrame.attrs key of a series' disks: the first track id not yet used
NEXT_TRACK = "next_track"


def _frame_radius_range(cfg: Config, shape) -> tuple[float, float] | None:
    """The configured radius range, px, checked against the frame: a disk larger than half
    the frame's longer side cannot be seen whole (and the coarse search's cost grows with
    rmax^2: 3000 px on a 283 px frame took minutes and GiBs), so rmax is capped there with
    a warning; a range wholly above it finds nothing (None, with a warning naming the
    option: a tiny frame holds no disk, as an empty one does not)."""
    rr = radius_range(cfg)
    if rr is None:
        raise ValueError("detect.radius_min: the disk radius range is not set")
    rmin, rmax = rr
    cap = 0.5 * float(max(shape[:2]))
    if rmin > cap:
        log.warning("detect.radius_min: %g px is more than half the frame (%d x %d px): no "
                    "disk of that size fits, none detected", rmin, shape[1], shape[0])
        return None
    if rmax > cap:
        log.warning("detect.radius_max: %g px capped at %g px, half the frame's longer side",
                    rmax, cap)
        rmax = cap
    return rmin, rmax


def _stage_detect(st: FrameState) -> None:
    from . import detect
    image = detection_image(st)
    rr = _frame_radius_range(st.cfg, image.shape)
    if rr is None:
        st.disks = detect.empty_disks()
    else:
        st.disks = detect.disks(
            image, radius_range=rr, refine=st.cfg.detect.refine,
            polarity=st.cfg.detect.polarity,
            min_quality=st.cfg.detect.min_quality, roi=st.cfg.run.roi, prior=st.prior,
            blur="auto" if st.cfg.detect.blur_auto else st.cfg.detect.blur,
            downscale=st.cfg.detect.downscale,
            pixel_fit={"auto": "auto", "on": True, "off": False}[st.cfg.detect.pixel_fit])
    if st.prior is not None and (schema.TRACK in st.prior or not len(st.prior)):
        from .tracking import link
        # new tracks start above every id the series used (NEXT_TRACK rides on the disks
        # from frame to frame), so a disk that appears never takes a departed disk's id
        prior = st.prior if schema.TRACK in st.prior else st.prior.assign(**{schema.TRACK: 0})
        nxt = st.prior.attrs.get(NEXT_TRACK)
        st.disks[schema.TRACK] = link(prior, st.disks, next_id=nxt,
                                      max_displacement=st.cfg.run.max_displacement)
    else:
        st.disks[schema.TRACK] = st.disks[schema.ID].to_numpy()
    used = [int(st.disks[schema.TRACK].max()) + 1] if len(st.disks) else [0]
    if st.prior is not None and st.prior.attrs.get(NEXT_TRACK) is not None:
        used.append(int(st.prior.attrs[NEXT_TRACK]))
    if st.prior is not None and schema.TRACK in st.prior and len(st.prior):
        used.append(int(st.prior[schema.TRACK].max()) + 1)
    st.disks.attrs[NEXT_TRACK] = max(used)


def _stage_walls(st: FrameState) -> None:
    from .walls import walls_from_options
    w = st.cfg.walls
    st.walls = walls_from_options(mode=w.mode, left=w.left, right=w.right, top=w.top,
                                  bottom=w.bottom, image=detection_image(st), disks=st.disks)


def _g2_box(st: FrameState, shape) -> tuple[int, int, int, int] | None:
    """The part of the frame the G^2 map is needed in: the ROI grown by the largest radius
    (a disk centred inside it reaches that far) plus the stencil's pixel; None: all."""
    roi = st.cfg.run.roi
    if roi is None:
        return None
    rr = radius_range(st.cfg)
    pad = int(np.ceil(rr[1] if rr else 0.0)) + 2
    h, w = shape
    x0, y0, x1, y1 = (int(round(v)) for v in roi)
    box = (max(0, x0 - pad), max(0, y0 - pad), min(w, x1 + pad), min(h, y1 + pad))
    return box if box[2] > box[0] and box[3] > box[1] else None


def _g2(st: FrameState) -> np.ndarray:
    if st.g2map is None:
        from . import photo
        fringe = st.frame.fringe
        ref = st.cfg.photo.reference
        try:
            refimg = _reference_fringe(ref, st.cfg) if ref else None
        except Exception as exc:    # named by its option, whichever stage first needs G^2
            raise ValueError(f"photo.reference: {' '.join(str(exc).split())}") from None
        if refimg is not None and refimg.shape != fringe.shape:
            raise ValueError(f"photo.reference: {ref} is {refimg.shape[1]}x{refimg.shape[0]} "
                             f"px, the frame {fringe.shape[1]}x{fringe.shape[0]}")
        box = _g2_box(st, fringe.shape)
        x0, y0, x1, y1 = box if box else (0, 0, fringe.shape[1], fringe.shape[0])
        part = fringe[y0:y1, x0:x1]
        if ref:  # the difference's G^2 isolates the response to the load
            g2 = photo.reference_difference(part, refimg[y0:y1, x0:x1],
                                            stencil=st.cfg.photo.stencil)
        else:
            g2 = photo.g2_map(part, stencil=st.cfg.photo.stencil)
        if box:
            # only the ROI (and the disks reaching out of it) is analysed: outside it the
            # map is 0 and costs no computation
            st.g2map = np.zeros(fringe.shape, np.float32)
            st.g2map[y0:y1, x0:x1] = g2
        else:
            st.g2map = g2
    return st.g2map


def _reference_fringe(path: str, cfg: Config) -> np.ndarray:
    from .frames import list_frames, load_frame
    opts = dataclasses.asdict(cfg.input)
    refs = list_frames([path], layout=cfg.input.layout, particle_token=cfg.input.particle_token,
                       fringe_token=cfg.input.fringe_token)
    return load_frame(refs[0], **opts).fringe


def _stage_contacts(st: FrameState) -> None:
    from .contacts import find_contacts
    c = st.cfg.contacts
    st.contacts = find_contacts(st.disks, st.frame.fringe, gap_tol=c.gap_tol, validate=c.validate,
                                threshold=c.threshold,
                                touch_threshold=c.touch_threshold if c.faint_touches else None,
                                touch_gap=c.touch_gap, inset=c.inset, walls=st.walls,
                                press_gap=c.press_gap, force_fit=c.force_fit,
                                fit_threshold=c.fit_threshold, fit_blur=c.fit_blur,
                                fit_cap=c.fit_cap, fit_radius=c.fit_radius,
                                # the frame's one G^2 map (the photo stage reuses it), so the
                                # g2 column is photo.contact_columns' whatever is validated
                                g2=_g2(st))


def valid_contacts(contacts: pd.DataFrame) -> pd.DataFrame:
    if contacts is None or schema.VALID not in contacts:
        return contacts
    return contacts[contacts[schema.VALID].astype(bool)].reset_index(drop=True)


def radius_classes(r: np.ndarray, *, spread: float = 0.1) -> list[float]:
    """Representative radii to calibrate at: the median when radii vary by < ``spread``,
    else the medians of the groups split at the largest relative gaps (at most 3)."""
    r = np.sort(np.asarray(r, float)[np.isfinite(r)])
    if not len(r):
        return []
    if r[-1] <= r[0] * (1 + spread):
        return [float(np.median(r))]
    gaps = np.diff(np.log(r))
    cuts = sorted(np.argsort(gaps)[::-1][:2])
    cuts = [c for c in cuts if gaps[c] > np.log1p(spread / 2)]
    groups = np.split(r, [c + 1 for c in cuts])
    return [float(np.median(g)) for g in groups if len(g)]


@functools.lru_cache(maxsize=64)
def _calibration(f_sigma: float, radius_px: float, px_per_m: float, stencil: str, rim: float,
                 blur_sigma: float, polarity: str):
    from .calibration import calibrate
    # supersample 2 is within 1 % of 4 and 3x faster; cached per worker across frames
    return calibrate(f_sigma=f_sigma, radius_px=radius_px, px_per_m=px_per_m, stencil=stencil,
                     rim=rim, blur_sigma=blur_sigma, polarity=polarity, supersample=2)


def _stage_photo(st: FrameState) -> None:
    from . import photo
    p = st.cfg.photo
    g2 = _g2(st)
    cals = None
    if p.f_sigma is not None and st.cfg.input.px_per_mm is not None and len(st.disks):
        # radii rounded to 0.5 px so frames of one rig share cached calibrations
        cals = [_calibration(p.f_sigma, round(2 * rc) / 2, st.cfg.input.px_per_mm * 1000.0,
                             p.stencil, p.rim, p.blur_sigma, st.cfg.input.polarity)
                for rc in radius_classes(st.disks[schema.R].to_numpy())]
    i0 = p.i0 if p.i0 is not None else photo.fringe_amplitude(st.frame.fringe, st.disks)
    st.disks = photo.disk_columns(st.disks, g2, rim=p.rim, calibration=cals,
                                  fringe=st.frame.fringe, i0=i0, noise=None, stencil=p.stencil)
    if st.contacts is not None and len(st.contacts):
        st.contacts = photo.contact_columns(st.contacts, st.disks, g2)
    st.calibration = cals


def _stage_fabric(st: FrameState) -> None:
    from . import fabric
    from .network import build_network
    f = st.cfg.fabric
    vc = valid_contacts(st.contacts) if f.contacts == "valid" else st.contacts
    st.fabric_contacts = vc
    st.network = build_network(st.disks, vc, walls=st.walls)
    st.fabric = fabric.fabric_tensors(st.disks, vc, walls=st.walls, loop_centre=f.loop_centre,
                                      degenerate_tol=f.degenerate_tol, network=st.network)
    st.phase = fabric.phase_map(st.fabric, st.disks, vc)


def _network_contacts(st: FrameState) -> pd.DataFrame:
    """The contacts the fabric was built from (valid ones unless fabric.contacts = 'all')."""
    return st.fabric_contacts if st.fabric_contacts is not None else valid_contacts(st.contacts)


def _stage_loads(st: FrameState) -> None:
    if not st.cfg.loads:
        raise Skip("no load point in the config ([[loads]])")
    from .characteristics import resolve_loads
    st.loads = resolve_loads([dataclasses.asdict(ld) for ld in st.cfg.loads], st.disks,
                             _network_contacts(st), walls=st.walls)
    if st.loads is None or not len(st.loads):
        raise Skip("no load point lies on a detected grain")


def _stage_trace(st: FrameState) -> None:
    from .characteristics import trace
    t = st.cfg.trace
    st.curves = trace(st.disks, _network_contacts(st), st.fabric, st.loads, walls=st.walls,
                      field=t.field, elliptic=t.elliptic, max_steps=t.max_steps, step=t.step,
                      smooth_width=st.cfg.fabric.smooth, network=st.network,
                      degenerate_tol=st.cfg.fabric.degenerate_tol)


def _stage_chains(st: FrameState) -> None:
    from . import chains
    c = st.cfg.chains
    if st.loads is None or not len(st.loads):
        # no load point (the loads stage was skipped): an overview of the image's chains
        if c.without_load == "none":
            raise Skip("no load point, and chains.without_load = 'none'")
        if st.disks is None or not len(st.disks):
            raise Skip("no disk detected (and loads was skipped)")
        st.chains = chains.network_chains(st.disks, valid_contacts(st.contacts), k=c.k,
                                          cone_deg=c.cone_deg, min_grains=c.min_grains)
        return
    if c.method == "ridge":
        st.chains = chains.ridge_chains(_g2(st), st.loads, disks=st.disks, k=c.k,
                                        disk_scale=2.0 * float(np.median(st.disks[schema.R])),
                                        cone_deg=c.cone_deg, min_grains=c.min_grains)
    else:
        st.chains = chains.observed_chains(st.disks, valid_contacts(st.contacts), st.loads,
                                           k=c.k, cone_deg=c.cone_deg, min_grains=c.min_grains,
                                           memory=c.memory, strength=c.strength, select=c.select,
                                           min_ratio=c.min_ratio, stop_at_walls=c.stop_at_walls,
                                           straddle_deg=c.straddle_deg,
                                           branch_ratio=c.branch_ratio)


def _stage_score(st: FrameState) -> None:
    from .score import score_frame
    s = st.cfg.score
    st.score = score_frame(st.curves, st.chains, st.disks, valid_contacts(st.contacts), st.loads,
                           widths=tuple(s.widths), n_walks=s.null_walks, seed=s.seed,
                           fabric=st.fabric)


def _stage_overlay(st: FrameState) -> None:
    from .overlay import draw_overlay
    st.overlay = draw_overlay(st.frame, disks=st.disks, contacts=st.contacts, fabric=st.fabric,
                              loads=st.loads, curves=st.curves, chains=st.chains, walls=st.walls,
                              px_per_mm=st.cfg.input.px_per_mm,
                              background=st.cfg.output.overlay_background)


_RUNNERS = {
    "detect": _stage_detect, "walls": _stage_walls, "contacts": _stage_contacts,
    "photo": _stage_photo, "fabric": _stage_fabric, "loads": _stage_loads, "trace": _stage_trace,
    "chains": _stage_chains, "score": _stage_score, "overlay": _stage_overlay,
}

# what each stage writes: (output name, file, attribute)
_WRITES = {
    "detect": [("disks", schema.DISKS_FILE, "disks")],
    "contacts": [("contacts", schema.CONTACTS_FILE, "contacts")],
    "fabric": [("fabric", schema.FABRIC_FILE, "fabric")],
    "trace": [("curves", schema.CURVES_FILE, "curves")],
    "chains": [("chains", schema.CHAINS_FILE, "chains")],
    "score": [("score", schema.SCORE_FILE, "score")],
    "overlay": [("overlay", schema.OVERLAY_FILE, "overlay")],
    # photo adds columns to disks.csv and contacts.csv: rewritten after it
    "photo": [("disks", schema.DISKS_FILE, "disks"), ("contacts", schema.CONTACTS_FILE, "contacts")],
}


def _write(sink: FolderSink, name: str, value: Any) -> str:
    if isinstance(value, pd.DataFrame):
        return sink.table(name, value)
    if isinstance(value, np.ndarray):
        return sink.image(name, value)
    return sink.json(name, value)


def summary_row(ref, st: FrameState | None, status: str, error: str | None,
                seconds: float) -> dict:
    row: dict[str, Any] = {"frame": ref.name, "path": str(ref.path), "page": ref.page,
                           "status": status, "error": error or "", "seconds": round(seconds, 4)}
    if st is None:
        return row
    if st.disks is not None:
        row["n_disks"] = int(len(st.disks))
    if st.contacts is not None:
        vc = valid_contacts(st.contacts)
        row["n_contacts"] = int(len(vc))
        if vc is not None and schema.KIND in vc:
            row["n_wall_contacts"] = int((vc[schema.KIND] == schema.KIND_WALL).sum())
    if st.phase:
        for k, v in st.phase.items():
            if np.isscalar(v):
                row[k] = v
    if st.disks is not None and schema.G2 in st.disks and len(st.disks):
        row["g2_mean"] = float(np.nanmean(st.disks[schema.G2]))
    if st.score:
        from .score import flatten
        row.update({f"score_{k}": v for k, v in flatten(st.score).items()})
    return row


@dataclasses.dataclass
class FrameResult:
    row: dict
    disks: pd.DataFrame | None = None   # kept only for time series (seeds the next frame)


def process_frame(ref, cfg: Config, out_dir: str | Path, *, prior: pd.DataFrame | None = None,
                  key: str | None = None) -> FrameResult:
    """Run the planned stages on one frame and write its outputs to ``out_dir/<name>/``.

    Returns the frame's summary row (also stored in ``frame.json``) and, for time series,
    its disks. Never raises for a
    bad frame: the error is recorded and the row has status "failed".
    """
    from .frames import load_frame

    t_start = time.perf_counter()
    folder = Path(out_dir) / ref.name
    sink = FolderSink(folder, table_format=cfg.output.table_format)
    # an earlier run's frame.json must not vouch for outputs this run is overwriting: it
    # goes first and is rewritten last, so a run killed in between leaves the frame to redo
    try:
        (folder / schema.FRAME_FILE).unlink(missing_ok=True)
    except OSError:
        pass
    outputs = expand_outputs(cfg.output.outputs)
    stages = plan(outputs)
    timings: dict[str, float] = {}
    skipped: dict[str, str] = {}
    written: list[str] = []
    status, error, failed_stage = schema.STATUS_OK, None, None
    st: FrameState | None = None
    t_write = 0.0
    collect = _Collect()
    pe_log = logging.getLogger("photoelastic")
    pe_log.addHandler(collect)
    token = _FRAME.set(ref.name)
    try:
        t0 = time.perf_counter()
        frame = load_frame(ref, **dataclasses.asdict(cfg.input))
        timings["load"] = time.perf_counter() - t0
        st = FrameState(frame=frame, cfg=cfg, prior=prior)
        blocked: set[str] = set()
        root: dict[str, str] = {}     # a skipped stage's first cause, "stage: why"
        for stage in stages:
            missing = [d for d in STAGES[stage] if d in blocked
                       and d not in SOFT_DEPS.get(stage, ())]
            if missing:
                skipped[stage] = f"needs {missing[0]}, which was skipped"
                root[stage] = root[missing[0]]
                blocked.add(stage)
                continue
            t0 = time.perf_counter()
            try:
                _RUNNERS[stage](st)
            except Skip as why:
                skipped[stage] = str(why)
                root[stage] = f"{stage}: {why}"
                blocked.add(stage)
                continue
            except Exception as exc:
                failed_stage = stage
                raise exc
            finally:
                timings[stage] = time.perf_counter() - t0
            t0 = time.perf_counter()
            for out, fname, attr in _WRITES.get(stage, []):
                value = getattr(st, attr)
                if out in outputs and value is not None:
                    written.append(_write(sink, fname, value))
            t_write += time.perf_counter() - t0
        if "score" in blocked and "score" in outputs:
            # a requested score says why there is none, like a frame score_frame cannot score
            from .score import not_scored
            st.score = not_scored(root["score"], widths=tuple(cfg.score.widths))
            written.append(_write(sink, schema.SCORE_FILE, st.score))
        for stage in STAGES:
            if stage not in stages and stage not in skipped:
                skipped[stage] = "not needed for the requested outputs"
    except Exception as exc:  # a bad frame fails alone, with a one-line reason
        status = schema.STATUS_FAILED
        msg = " ".join(str(exc).split()) or type(exc).__name__
        error = f"{failed_stage}: {msg}" if failed_stage else msg
        _FRAME.reset(token)
        token = None
        log.warning("frame %s failed: %s", ref.name, error)
        log.debug("%s", traceback.format_exc())
    finally:
        if token is not None:
            _FRAME.reset(token)
        pe_log.removeHandler(collect)
    seconds = time.perf_counter() - t_start
    row = summary_row(ref, st, status, error, seconds)
    info = {
        "frame": ref.name, "path": str(ref.path), "page": ref.page,
        "pair": str(ref.pair) if getattr(ref, "pair", None) else None,
        "status": status, "error": error, "key": key, "version": __version__,
        "outputs": sorted(set(written)), "requested": list(outputs),
        "timings": {k: round(v, 5) for k, v in timings.items()},
        "write_seconds": round(t_write, 5),
        "skipped": skipped, "warnings": collect.messages, "summary": row,
    }
    if st is not None and st.calibration:
        info["calibration"] = [c.to_dict() for c in st.calibration]
    if st is not None and st.curves is not None and "loads" in st.curves.attrs:
        info["loads"] = st.curves.attrs["loads"]
    try:
        sink.json(schema.FRAME_FILE, info)
    except OSError as exc:  # pragma: no cover - disk full etc.
        row["status"], row["error"] = schema.STATUS_FAILED, f"cannot write frame.json: {exc}"
    keep = st.disks if (st is not None and cfg.run.series and status == schema.STATUS_OK) else None
    return FrameResult(row=row, disks=keep)
