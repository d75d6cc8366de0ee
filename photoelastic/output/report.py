"""The run report: one self-contained ``report.html`` built from an output folder.

Everything comes from files already written (``run.json``, ``summary.csv``, each
frame's ``frame.json`` and the tables it lists), so ``photoelastic report OUT`` rebuilds it
without recomputing. Only frame folders that resolve inside OUT are read
(:func:`photoelastic.output.results.frame_entries`). Every string that comes from a file
name, a config or an error message is HTML-escaped; thumbnails and plots (matplotlib,
:mod:`photoelastic.output.plots`) are embedded as data URIs, thumbnails link to the full
overlays by relative path.
"""

from __future__ import annotations

import base64
import json
import logging
from html import escape
from pathlib import Path
from urllib.parse import quote

import cv2
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from photoelastic import schema
from photoelastic.output import plots
from photoelastic.output.results import (
    FrameEntry,
    frame_entries,
    inside,
    read_frame_json,
    read_frame_table,
    read_json,
)
from photoelastic.output.sinks import FolderSink, listed_output, read_table
from photoelastic.output.verdict import dash_note, main_width, scored_mask, verdict, widths
from photoelastic.score.frame import departure_agreement
from photoelastic.score.nulls import NULL_KINDS

log = logging.getLogger(__name__)

_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#222;max-width:1400px}
h1{font-size:1.5em} h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;font-size:.85em} td,th{border:1px solid #ddd;padding:3px 6px}
th{background:#f3f3f3} td.num{text-align:right;font-variant-numeric:tabular-nums}
.failed{background:#fde2e2} .muted{color:#777} .thumbs{display:flex;flex-wrap:wrap;gap:10px}
.thumb{width:260px;font-size:.8em} .thumb img{width:260px;border:1px solid #ccc}
.plots{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}
code{background:#f5f5f5;padding:0 3px}
figure.plot{margin:0;max-width:660px} figure.plot img{max-width:100%}
figcaption{font-size:.85em;color:#444;margin-top:2px} .verdict{font-size:1.05em;font-weight:600}
.warn{background:#fff4d6;padding:4px 8px}
"""


_SUMMARY_COLUMNS = ("frame", "status", "error", "seconds", "n_disks", "n_contacts",
                    "n_wall_contacts", "n_rattlers", "z_mean", "frac_hyperbolic", "frac_elliptic",
                    "n_elliptic_clusters", "elliptic_cluster_max", "g2_mean")

#: frames whose overlay thumbnail is embedded in report.html (the rest are linked)
MAX_THUMBS = 200
#: frames whose tables feed the plots (the report of a very long run reads no more)
MAX_PLOT_FRAMES = 2000


def _read_table(folder: Path, name: str) -> pd.DataFrame | None:
    # frame names are text: "0001" must not become the number 1
    return read_table(folder, name, text=("frame",) if name == schema.SUMMARY_FILE else ())


def _thumb_uri(path: Path, width: int = 260) -> str | None:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        return None
    h, w = img.shape[:2]
    s = width / max(w, 1)
    if s < 1:
        img = cv2.resize(img, (width, max(1, round(h * s))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
    if not ok:
        return None
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode()


def _cell(v) -> str:
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return '<td class="num muted">-</td>'
        return f'<td class="num">{v:.4g}</td>'
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return f'<td class="num">{v}</td>'
    blank = v is None or (isinstance(v, float) and np.isnan(v))
    return f"<td>{escape('' if blank else str(v))}</td>"


def _table(df: pd.DataFrame, *, max_rows: int = 500, row_class=None) -> str:
    if df is None or not len(df):
        return '<p class="muted">none</p>'
    head = "".join(f"<th>{escape(str(c))}</th>" for c in df.columns)
    rows = []
    for _, r in df.head(max_rows).iterrows():
        cls = row_class(r) if row_class else ""
        rows.append(f'<tr class="{cls}">' + "".join(_cell(v) for v in r.to_numpy()) + "</tr>")
    more = (f'<p class="muted">{len(df) - max_rows} more rows in the CSV</p>'
            if len(df) > max_rows else "")
    return (f"<div style=\"overflow-x:auto\"><table><tr>{head}</tr>{''.join(rows)}</table>"
            f"</div>{more}")


def _half_angle(fab: pd.DataFrame) -> np.ndarray:
    """Characteristic half-angle theta (deg) of hyperbolic grains, tan theta = sqrt(|p2| / p1):
    how anisotropic P is where it predicts chains (45 deg for traceless P)."""
    ok = fab[[schema.PXX, schema.PXY, schema.PYY]].notna().all(axis=1)
    if schema.REGIME in fab:
        ok &= fab[schema.REGIME] == schema.HYPERBOLIC
    f = fab[ok]
    if not len(f):
        return np.array([])
    tr = (f[schema.PXX] + f[schema.PYY]).to_numpy()
    dev = np.hypot((f[schema.PXX] - f[schema.PYY]).to_numpy(), 2 * f[schema.PXY].to_numpy())
    p1, p2 = (tr + dev) / 2, (tr - dev) / 2
    good = (p1 > 0) & (p2 < 0)
    return np.degrees(np.arctan(np.sqrt(-p2[good] / p1[good])))


def _figure(title: str, fig: Figure | None) -> str:
    """A plot as a <figure> with its title as the caption (and the image's alt text)."""
    if fig is None:
        return ""
    t = escape(title)
    return (f'<figure class="plot"><img alt="{t}" src="{plots.png_uri(fig)}">'
            f"<figcaption>{t}</figcaption></figure>")


def build_report(out_dir: str | Path) -> Path:
    """Write ``out_dir/report.html`` from the outputs in ``out_dir``; returns its path.

    Parameters
    ----------
    out_dir : str or Path
        A run's output folder.

    Returns
    -------
    Path
        The report written, ``out_dir/report.html``.

    Notes
    -----
    Frames whose folder does not resolve inside ``out_dir`` (a tampered ``summary.csv``, a
    symlink out of the folder) or whose ``frame.json`` is not an object of the expected
    field types are left out, with a logged warning shown at the top of the report.
    """
    out = Path(out_dir)
    run = read_json(out / schema.RUN_FILE)
    notes: list[str] = []
    if run is not None and not isinstance(run, dict):
        notes.append(f"{schema.RUN_FILE} is not a JSON object: ignored")
        log.warning(notes[-1])
    run = run if isinstance(run, dict) else {}
    summary = _read_table(out, schema.SUMMARY_FILE)
    frames = [] if summary is None else [str(v) for v in summary.get("frame", [])]
    entries, skipped = frame_entries(out, summary)
    notes += skipped
    infos = {e.name: e.info for e in entries}
    inputs = run.get("inputs")
    inputs = inputs if isinstance(inputs, list) else []
    parts = [f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
             f"<title>photoelastic report</title><style>{_CSS}</style></head><body>",
             "<h1>photoelastic run report</h1>"]
    n_failed = int((summary["status"] == schema.STATUS_FAILED).sum()) if summary is not None \
        and "status" in summary else 0
    parts.append(
        f"<p>{len(frames)} frame(s), {n_failed} failed; version "
        f"{escape(str(run.get('photoelastic', '?')))}; "
        f"started {escape(str(run.get('started', '?')))}"
        f"; {escape(str(run.get('seconds', '?')))} s. Inputs: "
        + ", ".join(f"<code>{escape(str(i))}</code>" for i in inputs) + "</p>")
    if summary is not None and len(summary):
        parts.append(f'<p class="verdict">{escape(verdict(summary))}</p>')

    # failures first: they are what a user must act on
    parts.append("<h2>Failures</h2>")
    if summary is not None and n_failed:
        fail = summary[summary["status"] == schema.STATUS_FAILED]
        parts.append(_table(fail[[c for c in ("frame", "path", "error") if c in fail]]))
    else:
        parts.append('<p class="muted">none</p>')

    parts.append("<h2>Summary</h2><p class=\"muted\">every column is in summary.csv</p>")
    if summary is not None:
        show = [c for c in _SUMMARY_COLUMNS if c in summary.columns]
        parts.append(_table(summary[show], row_class=lambda r: "failed"
                            if r.get("status") == schema.STATUS_FAILED else ""))
    agg = run.get("score_summary")
    parts.append(_scores_section(summary, agg if isinstance(agg, dict) else None))
    parts.append(_timing_section(infos))
    parts.append(_stages_section(infos))
    plot_notes: list[str] = []
    parts.append(_plots_section(out, summary, entries, plot_notes))
    notes += plot_notes
    parts.append(_warnings_section(infos))
    parts.append(_skips_section(infos))
    parts.append(_thumbs_section(out, frames, {e.name: e for e in entries}))
    cfg = run.get("config")
    if cfg is not None:
        parts.append("<h2>Resolved configuration</h2><pre>"
                     + escape(json.dumps(cfg, indent=1)) + "</pre>")
    if run.get("versions"):
        parts.append("<h2>Versions and machine</h2><pre>"
                     + escape(json.dumps({"versions": run.get("versions"),
                                          "machine": run.get("machine")}, indent=1)) + "</pre>")
    if notes:
        # what the report left out, right under the title: a user must see it first
        parts.insert(2, "<h2>Report warnings</h2>" + "".join(
            f'<p class="warn">{escape(n)}</p>' for n in notes))
    # lets a headless browser (and a curious user) confirm that every embedded image decoded
    parts.append("<script>window.addEventListener('load',function(){var i=document.images,n=0;"
                 "for(var k=0;k<i.length;k++){if(i[k].complete&&i[k].naturalWidth>0)n++;}"
                 "document.body.setAttribute('data-images',n+'/'+i.length);});</script>")
    parts.append("</body></html>")
    html_text = "\n".join(parts)
    FolderSink(out).text(schema.REPORT_FILE, html_text)
    return out / schema.REPORT_FILE


def _thumbs_section(out: Path, frames: list[str], entries: dict[str, FrameEntry]) -> str:
    root = out.resolve()
    parts = ["<h2>Frames</h2>"]
    if len(frames) > MAX_THUMBS:
        parts.append(f'<p class="muted">thumbnails of the first {MAX_THUMBS} of {len(frames)} '
                     f'frames; the others link to their overlays</p>')
    parts.append("<div class=\"thumbs\">")
    for k, name in enumerate(frames):
        e = entries.get(name)
        info = e.info if e is not None else {}
        ov = out / name / schema.OVERLAY_FILE
        has_ov = (e is not None and listed_output(info, schema.OVERLAY_FILE) and ov.is_file()
                  and inside(root, ov))
        # each thumbnail is read, shrunk and embedded: 3000 of them made a 104 MB report
        uri = _thumb_uri(ov) if k < MAX_THUMBS and has_ov else None
        label = escape(name)
        href = quote(f"{name}/{schema.OVERLAY_FILE}")
        img = (f'<a href="{href}"><img alt="overlay of {label}" src="{uri}"></a>' if uri
               else f'<a href="{href}">overlay</a>' if has_ov
               else '<div class="muted">no overlay</div>')
        src = escape(str(info.get("path", "")))
        status = escape(str(info.get("status", "?")))
        parts.append(f'<div class="thumb">{img}<div title="{src}">{label} '
                     f'({status})<br><span class="muted">{src}</span></div></div>')
    parts.append("</div>")
    return "".join(parts)


def _scores_section(summary: pd.DataFrame | None, agg: dict | None = None) -> str:
    if summary is None:
        return ""
    cols = [c for c in summary.columns if c.startswith("score_")]
    if not cols:
        return "<h2>Scores</h2><p class=\"muted\">no frame was scored (no load points, or the " \
               "score output was not requested)</p>"
    keep = ["frame"] + [c for c in cols if c.startswith(("score_scored", "score_reason",
                                                        "score_f1_", "score_skill_",
                                                        "score_frechet", "score_direction",
                                                        "score_jaccard", "score_frac_hyp",
                                                        "score_tension"))]
    run_part = ""
    if agg:
        # the run's aggregate (run.json score_summary): counts, mean F1 and pooled skills
        label = {"n_frames": "n_frames (with a score.json)",
                 "n_tension": "n_tension (among the scored frames)"}
        rows = [{"quantity": label.get(k, k), "value": v} for k, v in agg.items()
                if k in ("n_frames", "n_scored", "n_tension", "not_scored")
                or k.startswith(("f1_w", "skill_pooled_", "frechet_d_", "jaccard_"))
                # the nulls' mean F1 beside the prediction's: what each skill is against
                or (k.endswith("_mean") and any(k.startswith(f"{n}_f1_w")
                                                for n in NULL_KINDS))]
        run_part = ("<p class=\"muted\">Over the run (run.json <code>score_summary</code>; "
                    "means over the scored frames, pooled skill = skill of the mean F1 "
                    "against the null's mean F1):</p>" + _table(pd.DataFrame(rows)))
    note = dash_note(summary, keep)
    return ("<h2>Scores (prediction and null baselines)</h2>"
            "<p class=\"muted\">The sentence under the title says what the numbers below "
            "mean. F1 of the predicted characteristics against the observed chains "
            "within a buffer of w disk diameters; skill = (F1 - F1_null) / (1 - F1_null) for "
            "each null predictor (straight, fixed +-30 deg, random walk): 1 is perfect, 0 no "
            "better than the null, below 0 worse; best_null is the null with the highest F1 "
            "on the frame.</p>"
            + run_part + _table(summary[keep])
            + (f'<p class="muted">{note}</p>' if note else ""))


def _timing_section(infos: dict) -> str:
    rows: dict[str, list[float]] = {}
    for info in infos.values():
        for stage, t in (info.get("timings") or {}).items():
            rows.setdefault(str(stage), []).append(float(t))
    if not rows:
        return ""
    df = pd.DataFrame([{"stage": k, "frames": len(v), "mean_s": float(np.mean(v)),
                        "median_s": float(np.median(v)), "total_s": float(np.sum(v))}
                       for k, v in rows.items()])
    return "<h2>Time per stage</h2>" + _table(df)


#: frame.json's reason for a stage the requested outputs do not need
NOT_NEEDED = "not needed for the requested outputs"


def _stages_section(infos: dict) -> str:
    """Per frame, which stages ran (their seconds), were skipped for a reason of the frame's
    own ("skipped": the Skipped stages table says why) or were not needed ("-")."""
    order: dict[str, None] = {}
    for info in infos.values():
        for stage in list(info.get("timings") or {}) + list(info.get("skipped") or {}):
            order.setdefault(str(stage), None)
    if not order:
        return ""
    rows = []
    for name, info in infos.items():
        timings, skipped = info.get("timings") or {}, info.get("skipped") or {}
        row: dict[str, str] = {"frame": name}
        for stage in order:
            why = skipped.get(stage)
            if why is not None:
                row[stage] = "-" if why == NOT_NEEDED else "skipped"
            elif stage in timings:
                row[stage] = f"{float(timings[stage]):.3f}"
            else:
                row[stage] = ""
        rows.append(row)
    return ("<h2>Stages run per frame</h2><p class=\"muted\">seconds of each stage that ran; "
            "skipped: the frame did not allow it (Skipped stages says why); -: not needed for "
            "the requested outputs</p>" + _table(pd.DataFrame(rows)))


def _skips_section(infos: dict) -> str:
    rows = []
    for name, info in infos.items():
        for stage, why in (info.get("skipped") or {}).items():
            if why != NOT_NEEDED:
                rows.append({"frame": name, "stage": str(stage), "reason": str(why)})
    if not rows:
        return ""
    return "<h2>Skipped stages</h2>" + _table(pd.DataFrame(rows))


def _warnings_section(infos: dict) -> str:
    rows = [{"frame": name, "warning": w} for name, info in infos.items()
            for w in (info.get("warnings") or [])]
    if not rows:
        return ""
    return "<h2>Warnings</h2>" + _table(pd.DataFrame(rows))


def _num(df: pd.DataFrame, col: str) -> np.ndarray:
    return pd.to_numeric(df[col], errors="coerce").to_numpy(float)


class _FrameData:
    """What the plots need from the frames' tables, gathered in one pass over the frames."""

    def __init__(self) -> None:
        self.g2: list[np.ndarray] = []
        self.fn: list[np.ndarray] = []
        self.aniso: list[np.ndarray] = []
        self.closure: list[np.ndarray] = []
        self.closure_null: list[np.ndarray] = []
        self.lengths: list[np.ndarray] = []
        self.pred: list[float] = []
        self.obs: list[float] = []
        self.regime: tuple[str, pd.DataFrame] | None = None

    def add(self, e: FrameEntry, root: Path, notes: list[str]) -> None:
        d = read_frame_table(e, schema.DISKS_FILE, root, notes)
        f = read_frame_table(e, schema.FABRIC_FILE, root, notes)
        fc = read_frame_table(e, schema.FORCES_FILE, root, notes)
        ch = read_frame_table(e, schema.CHAINS_FILE, root, notes)
        if fc is not None and schema.FN in fc:
            self.fn.append(_num(fc, schema.FN))
        if d is not None and schema.G2 in d:
            self.g2.append(_num(d, schema.G2))
        if f is not None and {schema.PXX, schema.PXY, schema.PYY} <= set(f.columns):
            self.aniso.append(_half_angle(f))
        if f is not None and schema.CLOSURE in f and schema.CLOSURE_NULL in f:
            self.closure.append(_num(f, schema.CLOSURE))
            self.closure_null.append(_num(f, schema.CLOSURE_NULL))
        if ch is not None and schema.CHAIN in ch and len(ch):
            self.lengths.append(ch.groupby(schema.CHAIN).size().to_numpy())
        if (self.regime is None and d is not None and f is not None and len(d)
                and {schema.ID, schema.X, schema.Y, schema.R} <= set(d.columns)
                and {schema.ID, schema.REGIME} <= set(f.columns)):
            m = d[[schema.ID, schema.X, schema.Y, schema.R]].merge(
                f[[schema.ID, schema.REGIME]].drop_duplicates(schema.ID), on=schema.ID,
                how="left")
            self.regime = (e.name, m)
        sc = read_frame_json(e, schema.SCORE_FILE, root) or {}
        deps = sc.get("departures")
        for rec in deps if isinstance(deps, list) else []:
            if not isinstance(rec, dict):
                continue
            p, o = rec.get("predicted_deg"), rec.get("observed_deg")
            if isinstance(p, (int, float)) and isinstance(o, (int, float)):
                self.pred.append(float(p))
                self.obs.append(float(o))


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.array([])


def _plots_section(out: Path, summary: pd.DataFrame | None, entries: list[FrameEntry],
                   notes: list[str]) -> str:
    if summary is None or not len(summary):
        return ""
    root = out.resolve()
    fd = _FrameData()
    for e in entries[:MAX_PLOT_FRAMES]:
        try:
            fd.add(e, root, notes)
        except (ValueError, TypeError, KeyError) as exc:
            # a hand-edited table (text in a number column): the frame is left out, not the report
            notes.append(f"frame {e.name!r}: its tables could not be plotted ({exc})")
            log.warning(notes[-1])
    n_read = min(len(entries), MAX_PLOT_FRAMES)
    over = f"{n_read} frame(s)" + (f", the first {MAX_PLOT_FRAMES} of {len(entries)}"
                                   if len(entries) > MAX_PLOT_FRAMES else "")
    figs = []
    fn, g2 = _cat(fd.fn), _cat(fd.g2)
    if fn.size:
        figs.append(_figure(f"contact force distribution P(f / <f>), normal forces of "
                            f"forces.csv over {over}", plots.distribution(fn, symbol="f")))
    elif g2.size:
        figs.append(_figure(f"per-disk G^2 distribution P(G^2 / <G^2>) over {over} (no "
                            f"forces.csv: G^2 stands in for the load each disk carries)",
                            plots.distribution(g2, symbol="G^2")))
    if fd.lengths:
        figs.append(_figure(f"observed chain lengths over {over}",
                            plots.chain_lengths(_cat(fd.lengths))))
    if fd.regime is not None:
        name, m = fd.regime
        figs.append(_figure(f"stress regime of each grain, frame {name} (the first frame with "
                            f"disks and fabric tables)", plots.regime_map(
                                _num(m, schema.X), _num(m, schema.Y), _num(m, schema.R),
                                [str(v) for v in m[schema.REGIME]])))
    figs.append(_series(summary, {e.name: e.time for e in entries}))
    figs.append(_skill_plot(summary))
    if fd.closure:
        c, z = _cat(fd.closure), _cat(fd.closure_null)
        med = [f"{np.median(v[np.isfinite(v)]):.2f}" if np.isfinite(v).any() else "-"
               for v in (c, z)]
        figs.append(_figure(f"closure residual per grain (0: the relation holds; median "
                            f"{med[0]}, null {med[1]})", plots.histograms(
                                {"residual": c, "null: P of a random other grain": z},
                                xlabel="|adj(P) : s| / (|P| |s|)")))
    if fd.aniso:
        figs.append(_figure("P anisotropy: characteristic half-angle (hyperbolic grains)",
                            plots.histograms({"hyperbolic grains": _cat(fd.aniso)},
                                             xlabel="theta, degrees")))
    if fd.pred:
        ag = departure_agreement(fd.pred, fd.obs)
        r = f", r = {ag['r']:.2f})" if np.isfinite(ag["r"]) else ")"
        figs.append(_figure("chains leaving the loads: observed vs predicted angle off the "
                            f"load direction, deg (n = {ag['n']}{r}",
                            plots.departures(np.array(fd.pred), np.array(fd.obs))))
    body = "".join(f for f in figs if f)
    return f'<h2>Plots</h2><div class="plots">{body}</div>' if body else ""


def _series(summary: pd.DataFrame, times: dict[str, float | None]) -> str:
    names = [str(v) for v in summary["frame"]] if "frame" in summary else []
    panels: dict[str, dict[str, str]] = {   # y label -> {series label: summary column}
        "disks, contacts": {"disks": "n_disks", "contacts": "n_contacts"},
        "mean coordination z": {"z": "z_mean"},
        "hyperbolic fraction": {"hyperbolic": "frac_hyperbolic"},
    }
    w = main_width(widths(summary))
    if w is not None:
        panels[f"F1 at w = {w} d"] = {"prediction": f"score_f1_w{w}"} | {
            k.replace("_", " "): f"score_{k}_f1_w{w}" for k in NULL_KINDS}
    data = {}
    for ylabel, cols in panels.items():
        ser = {lab: _num(summary, c) for lab, c in cols.items() if c in summary}
        ser = {k: v for k, v in ser.items() if np.isfinite(v).any()}
        if ser:
            data[ylabel] = ser
    if not data or not names:
        return ""
    if len(names) == 1:
        rows = [{"quantity": f"{yl}: {lab}", "value": float(v[0])}
                for yl, ser in data.items() for lab, v in ser.items()]
        return ('<figure class="plot"><figcaption>one frame: its values (a time series needs '
                'two or more)</figcaption>' + _table(pd.DataFrame(rows)) + "</figure>")
    ts = [times.get(n) for n in names]
    known = all(t is not None for t in ts) and len(set(ts)) == len(ts)
    fig = plots.time_series(names, data, times=np.array(ts, float) if known else None)
    axis = "their times (frame.json or file names)" if known else "frame names"
    return _figure(f"time series over {len(names)} frames, against {axis}", fig)


def _skill_plot(summary: pd.DataFrame) -> str:
    scored = scored_mask(summary)
    if not scored.any():
        return ""
    values: dict[str, dict[str, np.ndarray]] = {}
    for k in (*NULL_KINDS, "best_null"):
        by_w = {w: _num(summary, f"score_skill_{k}_w{w}")[scored] for w in widths(summary)
                if f"score_skill_{k}_w{w}" in summary}
        if by_w:
            values[k] = by_w
    fig = plots.skills(values)
    return _figure(f"skill against each null over {int(scored.sum())} scored frame(s): dots "
                   "the frames, squares the median, bars the middle half of the frames "
                   "(axis linear in -1..1, logarithmic beyond)", fig)
