"""Frame records and loading one frame: the particle and fringe signals of a frame reference."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from photoelastic.io.decode import (
    CHANNELS,
    LAYOUTS,
    MAX_PIXELS,
    POLARITIES,
    _fail,
    _missing_partner,
    _read,
)
from photoelastic.io.signals import _channels, _grey

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameRef:
    """Where one frame comes from; cheap to build, no pixels.

    Attributes
    ----------
    path : Path
        Source file (the particle file in the paired layout), as found in the inputs.
    page : int
        Page within a TIFF stack (0 for single-image files).
    index : int
        Position of the frame in the whole listing (0, 1, ...).
    name : str
        Output name unique within the listing, safe as a folder name.
    pair : Path or None
        The fringe file in the paired layout, else None.
    missing_pair : Path or None
        Paired layout: the fringe file the particle file names but which was not found
        when listing (``pair`` is then None); :func:`load_frame` fails on this frame
        alone, naming the particle file and its missing partner.
    """

    path: Path
    page: int
    index: int
    name: str
    pair: Path | None = None
    missing_pair: Path | None = None


@dataclass
class Frame:
    """One decoded frame.

    Attributes
    ----------
    ref : FrameRef
    particle, fringe : (H, W) float32 arrays
        Intensities nominally in [0, 1]; non-finite values of float sources are kept.
        In the single layout both are the same array object: do not modify in place.
    polarity : {"dark", "bright"}
        Polariscope field (bright field: fringes dark on a light background). Nothing
        is inverted (the "colourdev" channel uses it to pick the unstressed colours).
    meta : dict
        JSON-ready facts about the source: ``format``, ``dtype``, ``bit_depth``,
        ``shape`` (as decoded, before channel selection), ``channels``, ``page``,
        ``layout``, ``has_nonfinite`` (particle or fringe); in the paired layout
        ``fringe_source`` holds the same facts for the fringe file.
    """

    ref: FrameRef
    particle: np.ndarray
    fringe: np.ndarray
    polarity: str
    meta: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The frame's output name (``ref.name``: the file stem, ``_p0003`` for a page)."""
        return self.ref.name


def _facts(img: np.ndarray, info: dict) -> dict:
    out = {"format": info["format"], "dtype": str(img.dtype), "bit_depth": info["bit_depth"],
           "shape": [int(s) for s in img.shape],
           "channels": 1 if img.ndim == 2 else int(img.shape[2]),
           "decoder_warnings": list(info.get("decoder_warnings", []))}
    if info.get("time") is not None:
        out["time"] = float(info["time"])      # a video frame's time, s
    return out


def _check_options(layout: str, particle_channel: str, fringe_channel: str,
                   crosstalk: float, polarity: str) -> None:
    if layout not in LAYOUTS:
        raise ValueError(f"layout: {layout!r} is not one of {', '.join(LAYOUTS)}")
    for key, val in (("particle_channel", particle_channel), ("fringe_channel", fringe_channel)):
        if val not in CHANNELS:
            raise ValueError(f"{key}: {val!r} is not one of {', '.join(CHANNELS)}")
    if not 0.0 <= float(crosstalk) <= 1.0:
        raise ValueError(f"crosstalk: {crosstalk!r} is outside [0, 1]")
    if polarity not in POLARITIES:
        raise ValueError(f"polarity: {polarity!r} is not one of {', '.join(POLARITIES)}")


def load_frame(ref: FrameRef, *, layout: str = "single", particle_channel: str = "red",
               fringe_channel: str = "green", crosstalk: float = 0.0, polarity: str = "dark",
               max_pixels: int = MAX_PIXELS, **ignored) -> Frame:
    """Decode one listed frame into float32 particle and fringe images.

    Parameters
    ----------
    ref : FrameRef
        From :func:`list_frames`.
    layout : {"single", "channels", "paired"}
        How the two signals are stored (see the module docstring).
    particle_channel, fringe_channel : {"grey", "red", "green", "blue", "chroma", "colourdev"}
        Channels of a colour image (layout "channels"); "grey" is the luma, "chroma" the
        colour saturation max(R, G, B) - min(R, G, B) (coloured disks on a white light),
        "colourdev" the colour distance from the frame's unstressed colours
        (:func:`colour_deviation`: white-light colour fringes as a dark-field signal,
        stress bright whatever the polariscope).
    crosstalk : float in [0, 1]
        Layout "channels": fraction of the particle channel subtracted from the
        fringe channel; the result is clipped at 0.
    polarity : {"dark", "bright"}
        Stored on the frame; nothing is inverted. The "colourdev" channel uses it to
        tell unstressed colours from dark fringes (:func:`unstressed_colours`).
    max_pixels : int
        Largest width x height decoded (each file of a pair): a larger image fails
        before it is decoded.
    **ignored
        Other input options (so the caller can pass a whole options mapping).

    Returns
    -------
    Frame
        ``particle`` and ``fringe`` are (H, W) float32, intensities nominally in [0, 1].

    Raises
    ------
    FrameError
        Unreadable file, a grey image in the channels layout, a paired frame without
        a partner or with a partner of another shape.
    ValueError
        An option outside its allowed values.
    """
    _check_options(layout, particle_channel, fringe_channel, crosstalk, polarity)
    img, info = _read(ref.path, ref.page, max_pixels)
    meta = _facts(img, info)
    meta.update(page=int(ref.page), layout=layout)
    pair_img = None
    if layout == "single":
        particle = fringe = _grey(img)
        _hint_channels(img, ref.path)
    elif layout == "channels":
        if img.ndim != 3:
            raise _fail(ref.path, "grey image, but layout 'channels' needs a colour image "
                                  "(use layout 'single' for grey frames)")
        particle, fringe = _channels(img, (particle_channel, fringe_channel), polarity)
        if crosstalk > 0:
            # np.maximum keeps NaN, so non-finite pixels stay visible to the stages
            fringe = np.maximum(fringe - np.float32(crosstalk) * particle, np.float32(0))
    else:
        if ref.pair is None:
            if ref.missing_pair is not None:
                raise _missing_partner(Path(ref.path), Path(ref.missing_pair))
            raise _fail(ref.path, "layout 'paired' but the frame has no fringe partner "
                                  "(list it with layout='paired')")
        if not os.path.lexists(ref.pair):  # removed since listing: the same error
            raise _missing_partner(Path(ref.path), Path(ref.pair))
        particle = _grey(img)
        pair_img, pair_info = _read(ref.pair, ref.page, max_pixels)
        fringe = _grey(pair_img)
        meta["fringe_source"] = _facts(pair_img, pair_info)
        meta["decoder_warnings"] += meta["fringe_source"]["decoder_warnings"]
        if fringe.shape != particle.shape:
            raise _fail(ref.path, f"image is {particle.shape[0]}x{particle.shape[1]} px (rows x "
                                  f"columns) but its fringe partner {ref.pair.name} is "
                                  f"{fringe.shape[0]}x{fringe.shape[1]} px")
    # Integer sources are finite by construction; only float sources need the scan.
    float_src = img.dtype.kind == "f" or (pair_img is not None and pair_img.dtype.kind == "f")
    arrays = (particle,) if fringe is particle else (particle, fringe)
    meta["has_nonfinite"] = bool(float_src and not all(np.isfinite(a).all() for a in arrays))
    return Frame(ref=ref, particle=particle, fringe=fringe, polarity=polarity, meta=meta)


#: channels whose mean absolute difference exceeds this fraction of the frame's range are
#: distinct signals (a two-colour rig: particles in red, fringes in green), not one grey scene
DISTINCT_CHANNELS = 0.1
#: ... and when some pair of channels correlates less than this (|Pearson r|)
INDEPENDENT_CHANNELS = 0.9


def _hint_channels(img: np.ndarray, path) -> None:
    """Say so when a colour frame read as grey holds distinct channels."""
    if img.ndim != 3 or img.shape[2] < 3:
        return
    step = max(1, int(np.sqrt(img.shape[0] * img.shape[1] / 250_000)))
    sub = img[::step, ::step, :3].astype(np.float32)
    span = float(sub.max() - sub.min())
    if span <= 0:
        return
    pairs = ((0, 1), (0, 2), (1, 2))
    diff = max(float(np.abs(sub[..., a] - sub[..., b]).mean()) for a, b in pairs) / span
    # monochromatic light seen by a colour camera scales one picture into every channel:
    # distinct signals are channels that do not predict each other
    flat = sub.reshape(-1, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.abs(np.asarray(np.corrcoef(flat.T))[np.triu_indices(3, 1)])
    # a flat channel (NaN correlation) predicts nothing: treated as independent
    least = float(np.min(np.where(np.isfinite(corr), corr, 0.0)))
    if diff > DISTINCT_CHANNELS and least < INDEPENDENT_CHANNELS:
        log.warning("%s: a colour frame with distinct channels read as grey (input.layout = "
                    "'single'): if one channel holds the particles and another the fringes, "
                    "set input.layout = 'channels' with particle_channel and fringe_channel "
                    "(docs/examples)", getattr(path, "name", path))

