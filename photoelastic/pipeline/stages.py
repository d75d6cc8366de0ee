"""The stage adapters and :func:`analyse_frame`: one frame in memory, every stage a thin call.

Each adapter reads its options from the config section of its stage and calls the public
function of its subpackage (``detect.disks``, ``contacts.find_contacts``, ...); the science
lives there. :func:`analyse_frame` runs the stages that the requested outputs need, in order,
and returns a :class:`~photoelastic.data.FrameData`; a stage that the frame does not allow is
skipped with the reason, and a stage that fails raises :class:`StageError` naming it.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import functools
import logging
import time
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from photoelastic import chains, contacts, detect, forces, output, photo, schema, score, theory
from photoelastic.data import FrameData
from photoelastic.io.frames import Frame, load_frame
from photoelastic.io.listing import list_frames
from photoelastic.output.report import NOT_NEEDED
from photoelastic.pipeline.config import Config
from photoelastic.pipeline.graph import ALL_OUTPUTS, SOFT_DEPS, STAGES, expand_outputs, plan
from photoelastic.pipeline.loads_file import file_loads
from photoelastic.pipeline.radius import detection_image, radius_range
from photoelastic.theory import closure

log = logging.getLogger(__name__)


class Skip(Exception):
    """A stage the frame does not allow; the message is the reason."""


class StageError(Exception):
    """A stage failed on a frame: ``stage`` names it, the message is the cause's."""

    def __init__(self, stage: str, cause: BaseException, data: FrameData | None = None) -> None:
        super().__init__(f"{stage}: {' '.join(str(cause).split()) or type(cause).__name__}")
        self.stage = stage
        self.cause = cause
        self.data = data    # what the stages before it gave


class _Collect(logging.Handler):
    """The warnings of one frame (FrameData.warnings, frame.json)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        # on the "photoelastic" logger, so it sees records before the console's
        # FrameNameFilter (on the root's handlers) prefixes them
        self.messages.append(f"{record.name}: {' '.join(record.getMessage().split())}")


@dataclasses.dataclass
class _Ctx:
    """What a stage adapter reads (the frame, the config, the series' previous frame) and
    the FrameData it fills."""

    frame: Frame
    cfg: Config
    prior: FrameData | None
    data: FrameData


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


def next_track_id(disks: pd.DataFrame, prior: pd.DataFrame | None, nxt: int | None) -> int:
    """The first track id not yet used after this frame: one above every id the frame and
    the series so far (``prior`` and its ``nxt``) used."""
    used = [int(disks[schema.TRACK].max()) + 1] if len(disks) and schema.TRACK in disks else [0]
    if nxt is not None:
        used.append(int(nxt))
    if prior is not None and schema.TRACK in prior and len(prior):
        used.append(int(prior[schema.TRACK].max()) + 1)
    return max(used)


#: below this radius (px) the detector's 'auto' polarity is unreliable (_stage_detect)
SMALL_DISKS = 6.0


def _stage_detect(st: _Ctx) -> None:
    prior = st.prior.disks if st.prior is not None else None
    nxt = st.prior.next_track if st.prior is not None else None
    image = detection_image(st.frame, st.cfg)
    rr = _frame_radius_range(st.cfg, image.shape)
    if rr is None:
        st.data.disks = detect.empty_disks()
    else:
        if rr[0] < SMALL_DISKS and st.cfg.detect.polarity == "auto":
            log.warning("detect: disks of radius %.1f px: below %.0f px the 'auto' polarity can "
                        "take the gaps of a touching packing for disks of the other sign (ideal "
                        "touching disks of r 3-5 px: 65-69 %% of the circles real, 100 %% with "
                        "the polarity given); set detect.polarity, or image the disks larger",
                        rr[0], SMALL_DISKS)
        st.data.disks = detect.disks(
            image, radius_range=rr, refine=st.cfg.detect.refine,
            polarity=st.cfg.detect.polarity,
            min_quality=st.cfg.detect.min_quality, roi=st.cfg.run.roi, prior=prior,
            blur="auto" if st.cfg.detect.blur_auto else st.cfg.detect.blur,
            downscale=st.cfg.detect.downscale,
            pixel_fit={"auto": "auto", "on": True, "off": False}[st.cfg.detect.pixel_fit],
            rim=False)
        if st.cfg.detect.rim and st.cfg.detect.refine and st.cfg.detect.downscale >= 1.0:
            # detect.disks(rim=True), with the fit kept for frame.json
            st.data.disks, st.data.rim = detect.correct_rim(image, st.data.disks, rmin=rr[0],
                                                            roi=st.cfg.run.roi)
    if prior is not None and (schema.TRACK in prior or not len(prior)):
        # new tracks start above every id the series used (next_track rides from frame to
        # frame), so a disk that appears never takes a departed disk's id
        linked = prior if schema.TRACK in prior else prior.assign(**{schema.TRACK: 0})
        # a disk the previous frame missed (st.prior.lost) is linked over it
        st.data.disks[schema.TRACK], st.data.lost = detect.link_series(
            linked, st.prior.lost if st.prior is not None else None, st.data.disks,
            next_id=nxt, max_displacement=st.cfg.run.max_displacement)
    else:
        st.data.disks[schema.TRACK] = st.data.disks[schema.ID].to_numpy()
    st.data.next_track = next_track_id(st.data.disks, prior, nxt)


def _stage_walls(st: _Ctx) -> None:
    w = st.cfg.walls
    st.data.walls = detect.walls_from_options(
        mode=w.mode, left=w.left, right=w.right, top=w.top, bottom=w.bottom,
        image=detection_image(st.frame, st.cfg), disks=st.data.disks)


def _g2_box(st: _Ctx, shape) -> tuple[int, int, int, int] | None:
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


def _g2(st: _Ctx) -> np.ndarray:
    if st.data.g2map is None:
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
            assert refimg is not None
            g2 = photo.reference_difference(part, refimg[y0:y1, x0:x1],
                                            stencil=st.cfg.photo.stencil,
                                            smooth=st.cfg.photo.smooth)
        else:
            g2 = photo.g2_map(part, stencil=st.cfg.photo.stencil, smooth=st.cfg.photo.smooth)
        if box:
            # only the ROI (and the disks reaching out of it) is analysed: outside it the
            # map is 0 and costs no computation
            st.data.g2map = np.zeros(fringe.shape, np.float32)
            st.data.g2map[y0:y1, x0:x1] = g2
        else:
            st.data.g2map = g2
    return st.data.g2map


def _reference_fringe(path: str, cfg: Config) -> np.ndarray:
    opts = dataclasses.asdict(cfg.input)
    refs = list_frames([path], layout=cfg.input.layout, particle_token=cfg.input.particle_token,
                       fringe_token=cfg.input.fringe_token)
    return load_frame(refs[0], **opts).fringe


def _stage_contacts(st: _Ctx) -> None:
    c = st.cfg.contacts
    d = st.data.disks
    assert d is not None    # the detect stage runs first
    xyr = (d[k].to_numpy(dtype=float) for k in (schema.X, schema.Y, schema.R))
    st.data.contact_gap = (contacts.calibrate_gap(*xyr, margin=c.gap_tol) if c.calibrate_gap
                           else contacts.fixed_gap(d[schema.R].to_numpy(dtype=float), c.gap_tol))
    st.data.contacts = contacts.find_contacts(
        st.data.disks, st.frame.fringe, gap_tol=st.data.contact_gap, validate=c.validate,
        threshold=c.threshold, touch_threshold=c.touch_threshold if c.faint_touches else None,
        touch_gap=c.touch_gap, inset=c.inset, walls=st.data.walls, press_gap=c.press_gap,
        force_fit=c.force_fit, fit_threshold=c.fit_threshold, fit_blur=c.fit_blur,
        fit_cap=c.fit_cap, fit_radius=c.fit_radius, gap_dip=c.gap_dip or None,
        # the visible-gap test reads the disks against their background
        particle=detection_image(st.frame, st.cfg),
        # the frame's one G^2 map (the photo stage reuses it), so the g2 column is
        # photo.contact_columns' whatever is validated
        g2=_g2(st))


def valid_contacts(table: pd.DataFrame | None) -> pd.DataFrame | None:
    """The rows of a contacts table marked valid (all rows when it has no ``valid`` column)."""
    if table is None or schema.VALID not in table:
        return table
    return contacts.valid_only(table)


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
    # supersample 2 is within 1 % of 4 and 3x faster; cached per worker across frames
    return photo.calibrate(f_sigma=f_sigma, radius_px=radius_px, px_per_m=px_per_m, stencil=stencil,
                     rim=rim, blur_sigma=blur_sigma, polarity=polarity, supersample=2)


def _stage_photo(st: _Ctx) -> None:
    p = st.cfg.photo
    g2 = _g2(st)
    cals = None
    assert st.data.disks is not None    # the detect stage runs first
    if p.f_sigma is not None and st.cfg.input.px_per_mm is not None and len(st.data.disks):
        # radii rounded to 0.5 px so frames of one rig share cached calibrations
        # the G^2 smoothing acts on the calibration's disk as a second blur
        blur = float(np.hypot(p.blur_sigma, p.smooth))
        cals = [_calibration(p.f_sigma, round(2 * rc) / 2, st.cfg.input.px_per_mm * 1000.0,
                             p.stencil, p.rim, blur, st.cfg.input.polarity)
                for rc in radius_classes(st.data.disks[schema.R].to_numpy())]
    i0 = p.i0 if p.i0 is not None else photo.fringe_amplitude(st.frame.fringe, st.data.disks)
    st.data.disks = photo.disk_columns(st.data.disks, g2, rim=p.rim, calibration=cals,
                                       fringe=st.frame.fringe, i0=i0, noise=None,
                                       stencil=p.stencil, smooth=p.smooth)
    if st.data.contacts is not None and len(st.data.contacts):
        st.data.contacts = photo.contact_columns(st.data.contacts, st.data.disks, g2)
    if st.data.contacts is not None:
        # a lit disk carries force and needs two contacts: fewer is a miss worth a warning
        contacts.warn_loaded_without_contacts(st.data.disks, st.data.contacts)
    st.data.calibration = cals


def _stage_fabric(st: _Ctx) -> None:
    f = st.cfg.fabric
    vc = valid_contacts(st.data.contacts) if f.contacts == "valid" else st.data.contacts
    st.data.fabric_contacts = vc
    st.data.network = theory.build_network(st.data.disks, vc, walls=st.data.walls)
    st.data.fabric = theory.fabric_tensors(st.data.disks, vc, walls=st.data.walls,
                                           loop_centre=f.loop_centre,
                                           degenerate_tol=f.degenerate_tol,
                                           network=st.data.network)
    st.data.phase = theory.phase_map(st.data.fabric, st.data.disks, vc)


def _network_contacts(st: _Ctx) -> pd.DataFrame:
    """The contacts the fabric was built from (valid ones unless fabric.contacts = 'all')."""
    if st.data.fabric_contacts is not None:
        return st.data.fabric_contacts
    return valid_contacts(st.data.contacts)


def frame_loads(loads: list, name: str | None) -> list[tuple[int, dict]]:
    """The ``[[loads]]`` entries acting on the frame ``name`` (index, options without
    ``frames``): those without ``frames``, and those one of whose patterns matches it."""
    out = []
    for k, ld in enumerate(loads):
        d = dataclasses.asdict(ld)
        pats = d.pop("frames", None)
        if pats is None or (name is not None and any(fnmatch.fnmatchcase(name, p)
                                                     for p in pats)):
            out.append((k, d))
    return out


def _stage_loads(st: _Ctx) -> None:
    entries = list(st.cfg.loads) + file_loads(st.cfg.input.loads_file)
    if not entries:
        raise Skip("no load point in the config ([[loads]])")
    name = getattr(st.frame, "name", None)
    acting = frame_loads(entries, name)
    if not acting:
        raise Skip(f"no [[loads]] entry acts on frame {name} (their frames keys)")
    loads = theory.resolve_loads([d for _, d in acting], st.data.disks,
                                 _network_contacts(st), walls=st.data.walls)
    if loads is not None and len(loads):
        # source: the entry's index in the config's [[loads]], not among those acting here
        index = np.array([k for k, _ in acting])
        loads[schema.SOURCE] = index[loads[schema.SOURCE].to_numpy(dtype=int)]
    st.data.loads = loads
    if st.data.loads is None or not len(st.data.loads):
        raise Skip("no load point lies on a detected grain")


def _stage_trace(st: _Ctx) -> None:
    t = st.cfg.trace
    st.data.curves, st.data.load_traces = theory.trace(
        st.data.disks, _network_contacts(st), st.data.fabric, st.data.loads, walls=st.data.walls,
        field=t.field, elliptic=t.elliptic, max_steps=t.max_steps, step=t.step,
        smooth_width=st.cfg.fabric.smooth, network=st.data.network,
        degenerate_tol=st.cfg.fabric.degenerate_tol, return_loads=True)


def _stage_chains(st: _Ctx) -> None:
    c = st.cfg.chains
    if st.data.loads is None or not len(st.data.loads):
        # no load point (the loads stage was skipped): an overview of the image's chains
        if c.without_load == "none":
            raise Skip("no load point, and chains.without_load = 'none'")
        if st.data.disks is None or not len(st.data.disks):
            raise Skip("no disk detected (and loads was skipped)")
        # the overview keeps Peters' 45 deg from the last link (network_chains' defaults)
        st.data.chains = chains.network_chains(st.data.disks, valid_contacts(st.data.contacts),
                                               k=c.k, min_grains=c.min_grains)
        return
    if c.method == "ridge":
        assert st.data.disks is not None    # loads resolved on detected disks
        st.data.chains = chains.ridge_chains(
            _g2(st), st.data.loads, disks=st.data.disks, k=c.k,
            disk_scale=2.0 * float(np.median(st.data.disks[schema.R])),
            cone_deg=c.cone_deg, min_grains=c.min_grains)
    else:
        st.data.chains = chains.observed_chains(
            st.data.disks, valid_contacts(st.data.contacts), st.data.loads, k=c.k,
            cone_deg=c.cone_deg, min_grains=c.min_grains, memory=c.memory,
            strength=c.strength, select=c.select, min_ratio=c.min_ratio,
            stop_at_walls=c.stop_at_walls, straddle_deg=c.straddle_deg,
            branch_ratio=c.branch_ratio, tie_ratio=c.tie_ratio)


def _stage_forces(st: _Ctx) -> None:
    f, p = st.cfg.forces, st.cfg.photo
    vc = valid_contacts(st.data.contacts)
    if vc is None or not len(vc):
        raise Skip("no valid contact to fit a force to")
    to_n = (p.f_sigma / (st.cfg.input.px_per_mm * 1000.0)
            if p.f_sigma is not None and st.cfg.input.px_per_mm is not None else None)
    fit = forces.fit_contact_forces(
        st.frame.fringe, st.data.disks, vc, loads=st.data.loads, blur=p.blur_sigma,
        cap=f.cap, mu=f.mu, rim=f.rim, radius=f.radius, restarts=f.restarts, iters=f.iters,
        to_newton=to_n, consistency=f.consistency, rng=f.rng)
    st.data.forces, st.data.balance = fit.forces, fit.balance
    if f.residual:
        st.data.residual = forces.residual_image(
            st.frame.fringe, st.data.disks, fit.forces, loads=fit.loads, blur=p.blur_sigma,
            cap=f.cap, rim=f.rim, to_newton=to_n)
    fab = st.data.fabric
    if fab is not None and len(fab) and len(st.data.forces):
        # each grain's stress from its fitted forces (over its quadron area) and the
        # closure residual of the theory's constitutive relation, beside P in fabric.csv
        stress = closure.grain_stress(st.data.disks, st.data.forces, area="quadron",
                                      fabric=fab)
        res = closure.closure_residual(fab, stress, rng=st.cfg.score.rng)
        extra = stress[[schema.ID, schema.SXX, schema.SXY, schema.SYY]].merge(
            res[[schema.ID, schema.CLOSURE, schema.CLOSURE_NULL]], on=schema.ID, how="left")
        keep = [c for c in fab.columns if c not in extra.columns or c == schema.ID]
        st.data.fabric = fab[keep].merge(extra, on=schema.ID, how="left")
        st.data.closure = closure.closure_summary(res)


def _stage_score(st: _Ctx) -> None:
    s = st.cfg.score
    st.data.score = score.score_frame(st.data.curves, st.data.chains, st.data.disks,
                                      valid_contacts(st.data.contacts), st.data.loads,
                                      widths=tuple(s.widths), n_walks=s.n_walks,
                                      rng=s.rng, fabric=st.data.fabric,
                                      load_traces=st.data.load_traces)
    if st.data.closure is not None:
        st.data.score["closure"] = st.data.closure


def _stage_overlay(st: _Ctx) -> None:
    d = st.data
    d.overlay = output.draw_overlay(st.frame, disks=d.disks, contacts=d.contacts, fabric=d.fabric,
                                    loads=d.loads, curves=d.curves, chains=d.chains,
                                    walls=d.walls, px_per_mm=st.cfg.input.px_per_mm,
                                    background=st.cfg.output.overlay_background,
                                    forces=d.forces, residual=d.residual)


_RUNNERS = {
    "detect": _stage_detect, "walls": _stage_walls, "contacts": _stage_contacts,
    "photo": _stage_photo, "fabric": _stage_fabric, "loads": _stage_loads, "trace": _stage_trace,
    "chains": _stage_chains, "forces": _stage_forces, "score": _stage_score,
    "overlay": _stage_overlay,
}


def _as_prior(prior: FrameData | pd.DataFrame | None) -> FrameData | None:
    if prior is None or isinstance(prior, FrameData):
        return prior
    return FrameData(disks=prior)   # a bare disks table: no series state beyond its ids


def analyse_frame(frame: Frame, cfg: Config | None = None, *,
                  outputs: Sequence[str] | str | None = None,
                  prior: FrameData | pd.DataFrame | None = None,
                  on_stage: Callable[[str, FrameData], None] | None = None) -> FrameData:
    """Analyse one loaded frame in memory: the stages its requested outputs need.

    Parameters
    ----------
    frame : Frame
        The loaded frame (:func:`photoelastic.load_frame`).
    cfg : Config, optional
        The configuration; None for the defaults (the disk radius range must then be given
        some other way: ``detect.radius_min``/``radius_max`` have no default).
    outputs : str or sequence of str, keyword-only
        The outputs wanted ("all", or disks, contacts, fabric, curves, chains, score,
        overlay); only the stages they need run. None: ``cfg.output.outputs``.
    prior : FrameData or DataFrame, optional, keyword-only
        In a time series, the previous frame's result (or its disks table): disks are seeded
        from it and track ids continue it.
    on_stage : callable, optional, keyword-only
        Called as ``on_stage(stage, data)`` after each stage that ran (a writer uses it to save
        each result as soon as it exists).

    Returns
    -------
    FrameData
        Every result of the stages that ran; ``skipped`` says why the others did not.

    Raises
    ------
    StageError
        When a stage fails; its message names the stage.
    ValueError
        An unknown output name.
    """
    cfg = cfg if cfg is not None else Config()
    requested = [outputs] if isinstance(outputs, str) else list(
        cfg.output.outputs if outputs is None else outputs)
    unknown = [o for o in requested if o not in ("all", *ALL_OUTPUTS)]
    if unknown:
        raise ValueError(f"outputs: unknown output {unknown[0]!r} (known: all, "
                         f"{', '.join(ALL_OUTPUTS)})")
    wanted = expand_outputs(requested)
    stages = plan(wanted)
    data = FrameData(name=getattr(frame, "name", "") or "", frame=frame)
    st = _Ctx(frame=frame, cfg=cfg, prior=_as_prior(prior), data=data)
    collect = _Collect()
    pe_log = logging.getLogger("photoelastic")
    pe_log.addHandler(collect)
    try:
        _input_warnings(frame)
        _run_stages(st, stages, wanted, on_stage)
    finally:
        pe_log.removeHandler(collect)
        data.warnings = collect.messages
    return data


def _input_warnings(frame: Frame) -> None:
    """What the decoder reported and the non-finite pixels the stages fill, as warnings of
    the frame (frame.json): both change results without failing anything."""
    meta = getattr(frame, "meta", None) or {}
    for msg in meta.get("decoder_warnings", []):
        log.warning("decoder: %s (the image is damaged: the frame is suspect)", msg)
    if meta.get("has_nonfinite"):
        arrays = [frame.particle] if frame.fringe is frame.particle else [frame.particle,
                                                                          frame.fringe]
        n = max(int(np.count_nonzero(~np.isfinite(a))) for a in arrays)
        log.warning("%d non-finite pixels (NaN/inf) filled before the analysis: the disks and "
                    "G^2 near them are unreliable", n)


def _run_stages(st: _Ctx, stages: list[str], wanted: tuple[str, ...],
                on_stage: Callable[[str, FrameData], None] | None) -> None:
    data, cfg = st.data, st.cfg
    blocked: set[str] = set()
    root: dict[str, str] = {}     # a skipped stage's first cause, "stage: why"
    for stage in stages:
        missing = [d for d in STAGES[stage] if d in blocked and d not in SOFT_DEPS.get(stage, ())]
        if missing:
            data.skipped[stage] = f"needs {missing[0]}, which was skipped"
            root[stage] = root[missing[0]]
            blocked.add(stage)
            continue
        t0 = time.perf_counter()
        try:
            _RUNNERS[stage](st)
        except Skip as why:
            data.skipped[stage] = str(why)
            root[stage] = f"{stage}: {why}"
            blocked.add(stage)
            continue
        except Exception as exc:
            raise StageError(stage, exc, data) from exc
        finally:
            data.timings[stage] = time.perf_counter() - t0
        if on_stage is not None:
            on_stage(stage, data)
    if "score" in blocked and "score" in wanted:
        # a requested score says why there is none, like a frame score_frame cannot score
        data.score = score.not_scored(root["score"], widths=tuple(cfg.score.widths))
        if on_stage is not None:
            on_stage("score", data)
    for stage in STAGES:
        if stage not in stages and stage not in data.skipped:
            data.skipped[stage] = NOT_NEEDED
