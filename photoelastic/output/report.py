"""The run report: one self-contained ``report.html`` built from an output folder.

Everything comes from files already written (``run.json``, ``summary.csv``, each
frame's ``frame.json``, ``overlay.png``, ``disks.csv``, ``fabric.csv``), so
``photoelastic report OUT`` rebuilds it without recomputing. Every string that
comes from a file name, a config or an error message is HTML-escaped; thumbnails
are embedded as data URIs and link to the full overlays by relative path.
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

from photoelastic import schema
from photoelastic.output.plots import histogram, line_chart, log_distribution, scatter
from photoelastic.output.sinks import FolderSink, listed_output, read_table
from photoelastic.score.frame import departure_agreement

log = logging.getLogger(__name__)

_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#222;max-width:1400px}
h1{font-size:1.5em} h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;font-size:.85em} td,th{border:1px solid #ddd;padding:3px 6px}
th{background:#f3f3f3} td.num{text-align:right;font-variant-numeric:tabular-nums}
.failed{background:#fde2e2} .muted{color:#777} .thumbs{display:flex;flex-wrap:wrap;gap:10px}
.thumb{width:260px;font-size:.8em} .thumb img{width:260px;border:1px solid #ccc}
.plots{display:flex;flex-wrap:wrap;gap:12px} code{background:#f5f5f5;padding:0 3px}
"""


_SUMMARY_COLUMNS = ("frame", "status", "error", "seconds", "n_disks", "n_contacts",
                    "n_wall_contacts", "n_rattlers", "z_mean", "frac_hyperbolic", "frac_elliptic",
                    "n_elliptic_clusters", "elliptic_cluster_max", "g2_mean")


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


#: frames whose overlay thumbnail is embedded in report.html (the rest are linked)
MAX_THUMBS = 200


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


def build_report(out_dir: str | Path) -> Path:
    """Write ``out_dir/report.html`` from the outputs in ``out_dir``; returns its path."""
    out = Path(out_dir)
    run = _read_json(out / schema.RUN_FILE) or {}
    summary = _read_table(out, schema.SUMMARY_FILE)
    frames = [] if summary is None else list(summary.get("frame", pd.Series([], dtype=str)))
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
        + ", ".join(f"<code>{escape(str(i))}</code>" for i in run.get("inputs", [])) + "</p>")

    infos = {}
    for name in frames:
        info = _read_json(out / str(name) / schema.FRAME_FILE)
        if info:
            infos[str(name)] = info

    # failures first: they are what a user must act on
    parts.append("<h2>Failures</h2>")
    if summary is not None and n_failed:
        fail = summary[summary["status"] == schema.STATUS_FAILED][["frame", "path", "error"]]
        parts.append(_table(fail))
    else:
        parts.append('<p class="muted">none</p>')

    parts.append("<h2>Summary</h2><p class=\"muted\">every column is in summary.csv</p>")
    if summary is not None:
        show = [c for c in _SUMMARY_COLUMNS if c in summary.columns]
        parts.append(_table(summary[show], row_class=lambda r: "failed"
                            if r.get("status") == schema.STATUS_FAILED else ""))
    parts.append(_scores_section(summary, run.get("score_summary")))
    parts.append(_timing_section(infos))
    parts.append(_plots_section(out, summary, frames, infos))
    parts.append(_warnings_section(infos))
    parts.append(_skips_section(infos))

    parts.append("<h2>Frames</h2>")
    if len(frames) > MAX_THUMBS:
        parts.append(f'<p class="muted">thumbnails of the first {MAX_THUMBS} of {len(frames)} '
                     f'frames; the others link to their overlays</p>')
    parts.append("<div class=\"thumbs\">")
    for k, name in enumerate(frames):
        name = str(name)
        ov = out / name / schema.OVERLAY_FILE
        # each thumbnail is read, shrunk and embedded: 3000 of them made a 104 MB report
        uri = _thumb_uri(ov) if (k < MAX_THUMBS
                                 and listed_output(infos.get(name), schema.OVERLAY_FILE)
                                 and ov.is_file()) else None
        status = infos.get(name, {}).get("status", "?")
        label = escape(name)
        href = quote(f"{name}/{schema.OVERLAY_FILE}")
        has_ov = listed_output(infos.get(name), schema.OVERLAY_FILE) and ov.is_file()
        img = (f'<a href="{href}"><img alt="overlay of {label}" src="{uri}"></a>' if uri
               else f'<a href="{href}">overlay</a>' if has_ov
               else '<div class="muted">no overlay</div>')
        src = escape(str(infos.get(name, {}).get("path", "")))
        parts.append(f'<div class="thumb">{img}<div title="{src}">{label} '
                     f'({escape(str(status))})<br><span class="muted">{src}</span></div></div>')
    parts.append("</div>")
    cfg = run.get("config")
    if cfg is not None:
        parts.append("<h2>Resolved configuration</h2><pre>"
                     + escape(json.dumps(cfg, indent=1)) + "</pre>")
    if run.get("versions"):
        parts.append("<h2>Versions and machine</h2><pre>"
                     + escape(json.dumps({"versions": run.get("versions"),
                                          "machine": run.get("machine")}, indent=1)) + "</pre>")
    # lets a headless browser (and a curious user) confirm that every embedded image decoded
    parts.append("<script>window.addEventListener('load',function(){var i=document.images,n=0;"
                 "for(var k=0;k<i.length;k++){if(i[k].complete&&i[k].naturalWidth>0)n++;}"
                 "document.body.setAttribute('data-images',n+'/'+i.length);});</script>")
    parts.append("</body></html>")
    html_text = "\n".join(parts)
    FolderSink(out).text(schema.REPORT_FILE, html_text)
    return out / schema.REPORT_FILE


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
                                                for n in ("straight", "fixed30",
                                                          "random_walk")))]
        run_part = ("<p class=\"muted\">Over the run (run.json <code>score_summary</code>; "
                    "means over the scored frames, pooled skill = skill of the mean F1 "
                    "against the null's mean F1):</p>" + _table(pd.DataFrame(rows)))
    return ("<h2>Scores (prediction and null baselines)</h2>"
            "<p class=\"muted\">F1 of the predicted characteristics against the observed chains; "
            "skill = (F1 - F1_null) / (1 - F1_null) for each null predictor.</p>"
            + run_part + _table(summary[keep]))


def _timing_section(infos: dict) -> str:
    rows: dict[str, list[float]] = {}
    for info in infos.values():
        for stage, t in (info.get("timings") or {}).items():
            rows.setdefault(stage, []).append(float(t))
    if not rows:
        return ""
    df = pd.DataFrame([{"stage": k, "frames": len(v), "mean_s": float(np.mean(v)),
                        "median_s": float(np.median(v)), "total_s": float(np.sum(v))}
                       for k, v in rows.items()])
    return "<h2>Time per stage</h2>" + _table(df)


def _skips_section(infos: dict) -> str:
    rows = []
    for name, info in infos.items():
        for stage, why in (info.get("skipped") or {}).items():
            if why != "not needed for the requested outputs":
                rows.append({"frame": name, "stage": stage, "reason": why})
    if not rows:
        return ""
    return "<h2>Skipped stages</h2>" + _table(pd.DataFrame(rows))


def _warnings_section(infos: dict) -> str:
    rows = [{"frame": name, "warning": w} for name, info in infos.items()
            for w in (info.get("warnings") or [])]
    if not rows:
        return ""
    return "<h2>Warnings</h2>" + _table(pd.DataFrame(rows))


def _plots_section(out: Path, summary: pd.DataFrame | None, frames: list,
                   infos: dict) -> str:
    if summary is None or not len(summary):
        return ""
    plots = []
    x = np.arange(len(summary))
    for title, cols in (("disks and contacts", ["n_disks", "n_contacts"]),
                        ("mean coordination z", ["z_mean"]),
                        ("hyperbolic fraction", ["frac_hyperbolic"])):
        ser = {c: pd.to_numeric(summary[c], errors="coerce").to_numpy()
               for c in cols if c in summary}
        if ser:
            plots.append(line_chart(title, x, ser))
    skill = {c: pd.to_numeric(summary[c], errors="coerce").to_numpy()
             for c in summary.columns if c.startswith("score_skill")}
    if skill:
        # one frame whose null nearly matches gives a skill of -10 or less and would flatten
        # the rest: the axis stops at [-1, 1], beyond it points sit on the edge
        plots.append(line_chart("skill vs nulls (axis clipped to -1..1)", x,
                                dict(list(skill.items())[:6]), ylim=(-1.0, 1.0)))
    g2, aniso, fn, clo, clo_null = [], [], [], [], []
    for name in frames[:2000]:
        info = infos.get(str(name))
        fc = _read_table(out / str(name), schema.FORCES_FILE) \
            if listed_output(info, schema.FORCES_FILE) else None
        if fc is not None and schema.FN in fc:
            fn.append(pd.to_numeric(fc[schema.FN], errors="coerce").to_numpy())
        d = _read_table(out / str(name), schema.DISKS_FILE) \
            if listed_output(info, schema.DISKS_FILE) else None
        if d is not None and schema.G2 in d:
            g2.append(pd.to_numeric(d[schema.G2], errors="coerce").to_numpy())
        f = _read_table(out / str(name), schema.FABRIC_FILE) \
            if listed_output(info, schema.FABRIC_FILE) else None
        if f is not None and schema.PXX in f:
            aniso.append(_half_angle(f))
        if f is not None and schema.CLOSURE in f:
            clo.append(pd.to_numeric(f[schema.CLOSURE], errors="coerce").to_numpy())
            clo_null.append(pd.to_numeric(f[schema.CLOSURE_NULL], errors="coerce").to_numpy())
    if fn:
        plots.append(log_distribution("contact force distribution P(f / <f>)",
                                      np.concatenate(fn), xlabel="log10 (f / <f>); y: log10 P"))
    if clo:
        c, z = np.concatenate(clo), np.concatenate(clo_null)
        med = [f"{np.median(v[np.isfinite(v)]):.2f}" if np.isfinite(v).any() else "-"
               for v in (c, z)]
        plots.append(histogram(f"closure residual per grain (0: the relation holds; median "
                               f"{med[0]}, null {med[1]})", c,
                               xlabel="|adj(P) : s| / (|P| |s|)"))
        plots.append(histogram("closure null: P from a random other grain", z,
                               xlabel="|adj(P') : s| / (|P'| |s|)"))
    if g2:
        plots.append(histogram("per-disk G^2", np.concatenate(g2), xlabel="G^2"))
    if aniso:
        plots.append(histogram("P anisotropy: characteristic half-angle (hyperbolic grains)",
                               np.concatenate(aniso), xlabel="theta, degrees"))
    dep = _departure_plot(out, frames, infos)
    if dep:
        plots.append(dep)
    if not plots:
        return ""
    return "<h2>Plots</h2><div class=\"plots\">" + "".join(plots) + "</div>"


def _departure_plot(out: Path, frames: list, infos: dict) -> str:
    """Scatter of the angle at which observed chains leave each load against the predicted
    characteristic's (score.json "departures"), with their correlation."""
    pred, obs = [], []
    for name in frames[:2000]:
        info = infos.get(str(name))
        if not listed_output(info, schema.SCORE_FILE):
            continue
        sc = _read_json(out / str(name) / schema.SCORE_FILE) or {}
        for rec in sc.get("departures") or []:
            if not isinstance(rec, dict):
                continue
            p, o = rec.get("predicted_deg"), rec.get("observed_deg")
            if isinstance(p, (int, float)) and isinstance(o, (int, float)):
                pred.append(float(p))
                obs.append(float(o))
    if not pred:
        return ""
    ag = departure_agreement(pred, obs)
    title = (f"chains leaving the loads: observed vs predicted angle off the load direction, "
             f"deg (n = {ag['n']}" + (f", r = {ag['r']:.2f})" if np.isfinite(ag["r"]) else ")"))
    return scatter(title, np.abs(pred), np.abs(obs),
                   xlabel="predicted characteristic, |angle| deg", lim=(0.0, 90.0),
                   diagonal=True)
