"""The report's plots, drawn with matplotlib on the Agg canvas and embedded as PNG data URIs.

Each function returns a :class:`matplotlib.figure.Figure` (or None when there is nothing to
draw) built without pyplot, so no global figure state is touched and the report can be built
from any thread; :func:`png_uri` turns one into the ``data:`` URI the report embeds.
"""

from __future__ import annotations

import base64
import functools
import unicodedata
from collections.abc import Mapping, Sequence

import cv2
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter, MaxNLocator, NullFormatter, NullLocator

from photoelastic import schema

#: colours of the stress regimes on the regime map (colour-blind safe, Okabe-Ito)
REGIME_COLOURS = {schema.HYPERBOLIC: "#0072B2", schema.ELLIPTIC: "#D55E00",
                  schema.DEGENERATE: "#CC79A7", schema.BOUNDARY: "#009E73",
                  schema.RATTLER: "#BBBBBB", "no P": "#F0E442"}
_PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
#: at most this many frame names are written under a categorical time axis
MAX_TICK_LABELS = 12


def _figure(width: float = 5.4, height: float = 3.3, rows: int = 1, sharex: bool = False,
            margins: tuple[float, float, float, float] = (0.75, 0.15, 0.55, 0.15)
            ) -> tuple[Figure, list[Axes]]:
    # fixed margins (inches: left, right, bottom, top): a constrained layout took 0.13 s
    # a figure, a third of the report's time
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    left, right, bottom, top = margins
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height,
                        top=1 - top / height, hspace=0.12 if rows > 1 else 0.2)
    axes = fig.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, list(axes)


def png_uri(fig: Figure) -> str:
    """A ``data:image/png;base64,...`` URI of ``fig``, its colours rounded to 16 levels a
    channel (multiples of 17, so white and black stay exact): half the bytes of full colour
    (the demo's regime map 51 KB, not 98 KB), no visible difference."""
    canvas = fig.canvas
    assert isinstance(canvas, FigureCanvasAgg)
    canvas.draw()
    rgb = np.asarray(canvas.buffer_rgba())[..., 2::-1]      # RGBA -> BGR for OpenCV
    levels = (np.round(rgb / 17.0) * 17).astype(np.uint8)
    ok, buf = cv2.imencode(".png", levels, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:  # pragma: no cover - an 8-bit 3-channel image always encodes
        raise ValueError("cannot encode a plot as PNG")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode()


@functools.lru_cache(maxsize=1)
def _font_chars() -> frozenset[int]:
    from matplotlib import font_manager
    from matplotlib.ft2font import FT2Font
    return frozenset(FT2Font(font_manager.findfont(font_manager.FontProperties()))
                     .get_charmap())


def label(text: object, *, width: int = 28) -> str:
    """``text`` safe to draw: no mathtext ($ escaped), no control characters, no glyph the
    font lacks (matplotlib would warn), at most ``width`` characters."""
    s = "".join(c if unicodedata.category(c)[0] != "C" and ord(c) in _font_chars() else "?"
                for c in str(text))
    if len(s) > width:
        s = s[:width - 1] + "\u2026"
    return s.replace("$", r"\$")


def _tame(values: object) -> np.ndarray:
    """Floats with inf as NaN and magnitudes above 1e100 clipped: the axis margins of a
    +-1e308 range overflow (a warning), and no quantity plotted here is that large."""
    v = np.asarray(values, float)
    return np.clip(np.where(np.isfinite(v), v, np.nan), -1e100, 1e100)


def distribution(values: np.ndarray, *, symbol: str, bins: int = 20) -> Figure | None:
    """P(v / <v>) of the positive values on log-log axes (logarithmic bins, a density)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    if v.size < 2 or np.ptp(v) <= 1e-12 * v.max():
        return None
    v = v / v.mean()
    edges = np.geomspace(v.min(), v.max() * (1 + 1e-9), bins + 1)
    counts, _ = np.histogram(v, bins=edges)
    dens = counts / (v.size * np.diff(edges))
    mid = np.sqrt(edges[:-1] * edges[1:])
    keep = counts > 0
    fig, (ax,) = _figure(margins=(0.75, 0.15, 0.55, 0.35))
    ax.plot(mid[keep], dens[keep], "o-", color=_PALETTE[0], ms=4, lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis, vals in ((ax.xaxis, mid[keep]), (ax.yaxis, dens[keep])):
        # whole decades: two labelled ticks at least, and no crowded minor-tick labels
        lo, hi = np.floor(np.log10(vals.min())), np.ceil(np.log10(vals.max()))
        (ax.set_xlim if axis is ax.xaxis else ax.set_ylim)(10.0 ** lo, 10.0 ** max(hi, lo + 1))
        axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(f"{symbol} / <{symbol}>")
    ax.set_ylabel(f"P({symbol} / <{symbol}>)")
    ax.grid(True, which="major", alpha=0.3)
    ax.set_title(f"n = {v.size}", fontsize=9, loc="right")     # above the axes: on no point
    return fig


def chain_lengths(lengths: np.ndarray) -> Figure | None:
    """Histogram of observed chain lengths (grains per chain), one bar per length."""
    n = np.asarray(lengths, int)
    if not n.size:
        return None
    fig, (ax,) = _figure(margins=(0.75, 0.15, 0.55, 0.35))
    ks, counts = np.unique(n, return_counts=True)
    ax.bar(ks, counts, width=0.8, color=_PALETTE[0])
    ax.set_xlabel("grains per chain")
    ax.set_ylabel("chains")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"{n.size} chains, median {np.median(n):g} grains", fontsize=9, loc="right")
    return fig


def regime_map(x: np.ndarray, y: np.ndarray, r: np.ndarray,
               regime: Sequence[str]) -> Figure | None:
    """The frame's disks coloured by stress regime, in image coordinates (y down)."""
    x, y, r = (np.asarray(a, float) for a in (x, y, r))
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(r) & (r > 0)
    if not ok.any():
        return None
    reg = np.array([s if s in REGIME_COLOURS else "no P" for s in regime], dtype=object)[ok]
    x, y, r = x[ok], y[ok], r[ok]
    span_x = np.ptp(np.r_[x - r, x + r]) or 1.0
    span_y = np.ptp(np.r_[y - r, y + r]) or 1.0
    w, legend_h = 4.8, 0.5
    ax_h = float(np.clip((w - 0.9) * span_y / span_x, 1.8, 6.0))
    fig, (ax,) = _figure(w, ax_h + 0.7 + legend_h, margins=(0.75, 0.15, 0.55 + legend_h, 0.15))
    colours = [REGIME_COLOURS[s] for s in reg]
    ax.add_collection(EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy",
                                        offsets=np.column_stack([x, y]),
                                        offset_transform=ax.transData, facecolors=colours,
                                        edgecolors="#333333", linewidths=0.3))
    ax.set_xlim(float((x - r).min()), float((x + r).max()))
    ax.set_ylim(float((y + r).max()), float((y - r).min()))    # image rows grow downwards
    ax.set_aspect("equal")
    ax.set_xlabel("x, px")
    ax.set_ylabel("y, px")
    present = [k for k in REGIME_COLOURS if (reg == k).any()]
    fig.legend(handles=[Patch(facecolor=REGIME_COLOURS[k], edgecolor="#333333",
                              label=f"{k} ({int((reg == k).sum())})") for k in present],
               loc="lower center", ncol=min(len(present), 3), fontsize=8, frameon=False)
    return fig


def _frame_ticks(ax: Axes, names: Sequence[str]) -> None:
    pos = np.arange(len(names), dtype=float)
    step = max(1, int(np.ceil(len(names) / MAX_TICK_LABELS)))
    ax.set_xticks(pos[::step], [label(n, width=16) for n in names[::step]], rotation=30,
                  ha="right", fontsize=8)
    ax.set_xlabel("frame")


def time_series(names: Sequence[str], panels: Mapping[str, Mapping[str, np.ndarray]], *,
                times: np.ndarray | None = None) -> Figure | None:
    """One panel per entry of ``panels`` (y label -> {series label: values per frame}), all
    against the frames' times when given, else against their names (at least two frames)."""
    panels = {k: v for k, v in panels.items() if v}
    if len(names) < 2 or not panels:
        return None
    # legends right of the panels, where they cover no line
    legend_w = 1.3 if any(len(v) > 1 for v in panels.values()) else 0.0
    fig, axes = _figure(6.4 + legend_w, 1.1 + 1.4 * len(panels), rows=len(panels), sharex=True,
                        margins=(0.8, 0.15 + legend_w, 0.95, 0.15))
    xs = np.asarray(times, float) if times is not None else np.arange(len(names), dtype=float)
    for ax, (ylabel, series) in zip(axes, panels.items()):
        for k, (name, ys) in enumerate(series.items()):
            ax.plot(xs, _tame(ys), "o-", ms=3, lw=1.2,
                    color=_PALETTE[k % len(_PALETTE)], label=label(name))
        ax.set_ylabel(label(ylabel), fontsize=9)
        ax.grid(True, alpha=0.3)
        if len(series) > 1:
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    if times is not None:
        axes[-1].set_xlabel("time, s")
    else:
        _frame_ticks(axes[-1], names)
    return fig


def skills(values: Mapping[str, Mapping[str, np.ndarray]]) -> Figure | None:
    """Each null's skill across frames: per-frame values as dots, the median with the
    25-75 % range of the frames as a bar, one colour per buffer width; a symmetric-log
    axis (linear in -1..1) keeps a frame at -15 from flattening the rest."""
    nulls = [k for k, by_w in values.items() if any(np.isfinite(v).any() for v in by_w.values())]
    if not nulls:
        return None
    widths = list(dict.fromkeys(w for k in nulls for w in values[k]))
    fig, (ax,) = _figure(6.4, 3.6, margins=(0.8, 0.15, 0.45, 0.4))
    rng = np.random.default_rng(0)      # the dots' jitter: the same picture every build
    off = np.linspace(-0.25, 0.25, len(widths)) if len(widths) > 1 else np.zeros(1)
    labelled: set[str] = set()
    for j, w in enumerate(widths):
        col = _PALETTE[j % len(_PALETTE)]
        for i, k in enumerate(nulls):
            v = _tame(values[k].get(w, []))
            v = v[np.isfinite(v)]
            if not v.size:
                continue
            xc = i + off[j]
            ax.scatter(xc + rng.uniform(-0.04, 0.04, v.size), v, s=9, color=col, alpha=0.35,
                       linewidths=0)
            q1, med, q3 = np.percentile(v, [25, 50, 75])
            ax.errorbar([xc], [med], yerr=[[med - q1], [q3 - med]], fmt="s", ms=6, color=col,
                        capsize=3, label=None if w in labelled else f"w = {label(w)} d")
            labelled.add(w)
    ax.axhline(0.0, color="#444444", lw=0.8)
    ax.axhline(1.0, color="#999999", lw=0.6, ls=":")
    ax.set_yscale("symlog", linthresh=1.0)
    lo = min(float(np.nanmin(np.concatenate([_tame(v) for k in nulls
                                             for v in values[k].values()]))), -1.0)
    top = int(np.ceil(np.log10(-lo) - 1e-9))
    step = max(1, int(np.ceil(top / 4)))          # at most ~4 labelled decades below -1
    decades = [-(10.0 ** e) for e in range(step, top + 1, step)]
    ax.set_yticks([*decades, -1.0, -0.5, 0.0, 0.5, 1.0])
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.set_ylim(lo * 1.15 if lo < -1 else -1.1, 1.1)
    ax.set_xticks(range(len(nulls)), [label(k.replace("_", " ")) for k in nulls])
    ax.set_xlim(-0.6, len(nulls) - 0.4)
    ax.set_ylabel("skill (1 perfect, 0 = null)")
    ax.grid(True, axis="y", alpha=0.3)
    # above the axes, where it covers no point
    ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=len(widths),
              frameon=False, borderaxespad=0.2)
    return fig


def histograms(series: Mapping[str, np.ndarray], *, xlabel: str,
               bins: int = 30) -> Figure | None:
    """Step histograms of the finite values of each series, on one shared range."""
    vals = {k: np.asarray(v, float)[np.isfinite(np.asarray(v, float))] for k, v in series.items()}
    vals = {k: v for k, v in vals.items() if v.size}
    if not vals:
        return None
    allv = np.concatenate(list(vals.values()))
    lo, hi = float(allv.min()), float(allv.max())
    if not hi - lo > 1e-12 * max(abs(lo), abs(hi), 1e-300) or not np.isfinite(hi - lo):
        # a flat (or overflowing) range: one bin around the value
        mid = 0.5 * lo + 0.5 * hi
        pad = min(abs(mid) * 0.1, 1e300) or 1.0
        lo, hi = mid - pad, mid + pad
    edges = np.linspace(lo, hi, bins + 1).tolist()
    fig, (ax,) = _figure(margins=(0.75, 0.15, 0.55, 0.4))
    for k, (name, v) in enumerate(vals.items()):
        ax.hist(np.clip(v, lo, hi), bins=edges, histtype="step", lw=1.5,
                color=_PALETTE[k % len(_PALETTE)],
                label=f"{label(name, width=40)} (n = {v.size})")
    ax.set_xlabel(label(xlabel, width=60))
    ax.set_ylabel("count")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    # above the axes, where it covers no bar
    ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=len(vals),
              frameon=False, borderaxespad=0.2)
    return fig


def departures(predicted: np.ndarray, observed: np.ndarray) -> Figure | None:
    """Observed against predicted |angle| (deg) off the load direction, with y = x."""
    p, o = np.abs(np.asarray(predicted, float)), np.abs(np.asarray(observed, float))
    ok = np.isfinite(p) & np.isfinite(o)
    if not ok.any():
        return None
    fig, (ax,) = _figure(4.2, 3.8)
    ax.plot([0, 90], [0, 90], ls="--", color="#999999", lw=1, label="observed = predicted")
    ax.scatter(p[ok], o[ok], s=16, color=_PALETTE[0], alpha=0.8, clip_on=False)
    ax.set_xlim(0, 90)
    ax.set_ylim(0, 90)
    ax.set_aspect("equal")
    ax.set_xlabel("predicted characteristic, |angle| deg")
    ax.set_ylabel("observed chain, |angle| deg")
    ax.legend(fontsize=8, loc="upper left")
    return fig
