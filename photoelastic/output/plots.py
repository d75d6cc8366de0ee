"""Tiny inline-SVG charts for the HTML report (no plotting dependency)."""

from __future__ import annotations

from html import escape

import numpy as np

_W, _H, _M = 420, 200, 36
_PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _axis(lo: float, hi: float) -> tuple[float, float]:
    if not np.isfinite(lo) or not np.isfinite(hi):
        return 0.0, 1.0
    # a span that overflows (+-1e308) or that float spacing cannot split into bins
    # (1 .. 1 + 1e-15) is drawn as a padded flat range around the middle
    span = hi - lo
    mid = 0.5 * lo + 0.5 * hi
    if hi <= lo or not np.isfinite(span) or span < 1e-9 * max(abs(lo), abs(hi)):
        pad = min(abs(mid) * 0.1, 1e300) or 1.0
        return mid - pad, mid + pad
    return lo, hi


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def _frame(title: str, x0: float, x1: float, y0: float, y1: float, xlabel: str) -> list[str]:
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{_W}" height="{_H}" '
           f'viewBox="0 0 {_W} {_H}" role="img" aria-label="{escape(title)}">',
           f'<rect x="0" y="0" width="{_W}" height="{_H}" fill="#fff"/>',
           f'<text x="{_W / 2}" y="14" text-anchor="middle" font-size="12">{escape(title)}</text>',
           f'<line x1="{_M}" y1="{_H - _M}" x2="{_W - 10}" y2="{_H - _M}" stroke="#444"/>',
           f'<line x1="{_M}" y1="22" x2="{_M}" y2="{_H - _M}" stroke="#444"/>',
           f'<text x="{_M}" y="{_H - _M + 14}" font-size="10">{_fmt(x0)}</text>',
           f'<text x="{_W - 10}" y="{_H - _M + 14}" font-size="10" text-anchor="end">'
           f'{_fmt(x1)}</text>',
           f'<text x="{_W / 2}" y="{_H - 8}" font-size="10" text-anchor="middle">'
           f'{escape(xlabel)}</text>',
           f'<text x="{_M - 3}" y="{_H - _M}" font-size="10" text-anchor="end">{_fmt(y0)}</text>',
           f'<text x="{_M - 3}" y="30" font-size="10" text-anchor="end">{_fmt(y1)}</text>']
    return out


def line_chart(title: str, x, series: dict[str, np.ndarray], *, xlabel: str = "frame",
               ylim: tuple[float, float] | None = None) -> str:
    """Lines (with dots) of several series against x; NaNs leave gaps. ``ylim``: the y axis
    is at most this range; values beyond it are drawn at its edge."""
    x = np.asarray(x, float)
    vals = (np.concatenate([np.asarray(v, float) for v in series.values()]) if series
            else np.array([]))
    fin = vals[np.isfinite(vals)]
    if ylim is not None:
        fin = np.clip(fin, *ylim)
    y0, y1 = _axis(float(fin.min()) if fin.size else 0.0, float(fin.max()) if fin.size else 1.0)
    x0, x1 = _axis(float(np.nanmin(x)) if x.size else 0.0, float(np.nanmax(x)) if x.size else 1.0)
    out = _frame(title, x0, x1, y0, y1, xlabel)

    def frac(v, a, b):
        # values far outside the axis (a flat axis drawn around +-1e308) stay on the canvas
        with np.errstate(over="ignore", invalid="ignore"):
            t = (v - a) / (b - a)
        return float(np.clip(t, -0.05, 1.05)) if np.isfinite(t) else 0.5

    def px(v):
        return _M + frac(v, x0, x1) * (_W - 10 - _M)

    def py(v):
        return _H - _M - frac(v, y0, y1) * (_H - _M - 22)

    for k, (name, ys) in enumerate(series.items()):
        col = _PALETTE[k % len(_PALETTE)]
        ys = np.asarray(ys, float)
        pts = [(px(a), py(b)) for a, b in zip(x, ys) if np.isfinite(a) and np.isfinite(b)]
        if len(pts) > 1:
            d = " ".join(f"{a:.1f},{b:.1f}" for a, b in pts)
            out.append(f'<polyline fill="none" stroke="{col}" stroke-width="1.5" points="{d}"/>')
        out += [f'<circle cx="{a:.1f}" cy="{b:.1f}" r="2.5" fill="{col}"/>' for a, b in pts]
        out.append(f'<text x="{_W - 12}" y="{30 + 12 * k}" font-size="10" fill="{col}" '
                   f'text-anchor="end">{escape(name)}</text>')
    out.append("</svg>")
    return "\n".join(out)


def histogram(title: str, values, *, bins: int = 30, xlabel: str = "") -> str:
    """Histogram of finite values."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return f'<p class="muted">{escape(title)}: no data</p>'
    lo, hi = _axis(float(v.min()), float(v.max()))
    counts, edges = np.histogram(v, bins=bins, range=(lo, hi))
    out = _frame(title, lo, hi, 0, float(counts.max()), xlabel)
    bw = (_W - 10 - _M) / bins
    for k, c in enumerate(counts):
        hgt = c / max(counts.max(), 1) * (_H - _M - 22)
        out.append(f'<rect x="{_M + k * bw:.1f}" y="{_H - _M - hgt:.1f}" width="{bw * 0.9:.1f}" '
                   f'height="{hgt:.1f}" fill="{_PALETTE[0]}"/>')
    out.append("</svg>")
    return "\n".join(out)


def scatter(title: str, x, y, *, xlabel: str = "", ylabel: str = "",
            lim: tuple[float, float] | None = None, diagonal: bool = False) -> str:
    """Points (x, y) of finite pairs, with the y = x line when ``diagonal``; ``lim`` sets
    both axes (else their data ranges). ``ylabel`` goes in the title's line."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size == 0:
        return f'<p class="muted">{escape(title)}: no data</p>'
    if lim is not None:
        x0, x1 = y0, y1 = lim
    else:
        x0, x1 = _axis(float(x.min()), float(x.max()))
        y0, y1 = _axis(float(y.min()), float(y.max()))
    head = f"{title} ({ylabel} against {xlabel})" if ylabel else title
    out = _frame(head, x0, x1, y0, y1, xlabel)

    def px(v):
        return _M + float(np.clip((v - x0) / (x1 - x0), -0.05, 1.05)) * (_W - 10 - _M)

    def py(v):
        return _H - _M - float(np.clip((v - y0) / (y1 - y0), -0.05, 1.05)) * (_H - _M - 22)

    if diagonal:
        a, b = max(x0, y0), min(x1, y1)
        if b > a:
            out.append(f'<line x1="{px(a):.1f}" y1="{py(a):.1f}" x2="{px(b):.1f}" '
                       f'y2="{py(b):.1f}" stroke="#999" stroke-dasharray="4 3"/>')
    out += [f'<circle cx="{px(a):.1f}" cy="{py(b):.1f}" r="2.5" fill="{_PALETTE[0]}" '
            f'fill-opacity="0.7"/>' for a, b in zip(x, y)]
    out.append("</svg>")
    return "\n".join(out)


def log_distribution(title: str, values, *, bins: int = 20, xlabel: str = "") -> str:
    """The probability density of positive values normalised by their mean, P(v / <v>),
    on log-log axes (log10 of both; logarithmic bins), the field's plot of force
    distributions."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    if v.size < 2:
        return f'<p class="muted">{escape(title)}: no data</p>'
    v = v / v.mean()
    edges = np.geomspace(v.min(), v.max() * (1 + 1e-9), bins + 1)
    counts, _ = np.histogram(v, bins=edges)
    dens = counts / (v.size * np.diff(edges))
    mid = np.sqrt(edges[:-1] * edges[1:])
    keep = counts > 0
    return scatter(f"{title} (n = {v.size})", np.log10(mid[keep]), np.log10(dens[keep]),
                   xlabel=xlabel or "log10 (v / <v>); y: log10 P")
