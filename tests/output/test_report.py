"""report.html: self-contained, escaped, rebuilt from files, and renders in a real browser."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.output.report import build_report
from photoelastic.output.sinks import FolderSink

EVIL = "<img src=x onerror=alert(1)>"


def _fake_run(out, names):
    rows = []
    for k, name in enumerate(names):
        s = FolderSink(out / name)
        img = np.zeros((60, 80, 3), np.uint8)
        img[10:50, 10:70] = (200, 40, 40)
        s.image(schema.OVERLAY_FILE, img)
        s.table(schema.DISKS_FILE, pd.DataFrame({schema.ID: [0, 1], schema.X: [1.0, 2.0],
                                                 schema.Y: [1.0, 2.0], schema.R: [3.0, 3.0],
                                                 schema.G2: [0.1, 0.3]}))
        s.table(schema.FABRIC_FILE, pd.DataFrame({schema.ID: [0, 1], schema.PXX: [1.0, np.nan],
                                                  schema.PXY: [0.5, np.nan],
                                                  schema.PYY: [-1.0, np.nan],
                                                  schema.AREA: [2.0, np.nan],
                                                  schema.REGIME: ["hyperbolic", "rattler"]}))
        failed = k == len(names) - 1
        s.json(schema.FRAME_FILE, {"frame": name, "status": "failed" if failed else "ok",
                                   "outputs": [schema.OVERLAY_FILE, schema.DISKS_FILE,
                                               schema.FABRIC_FILE],
                                   "timings": {"detect": 0.1, "contacts": 0.02},
                                   "skipped": {"trace": f"no load point {EVIL}"}})
        rows.append({"frame": name, "path": f"/data/{name}.png",
                     "status": "failed" if failed else "ok",
                     "error": f"cannot decode {EVIL}" if failed else "", "n_disks": 2,
                     "n_contacts": 1, "z_mean": 3.1 + k, "frac_hyperbolic": 0.5,
                     "score_f1_w1": 0.4, "score_skill_w1_straight": 0.2})
    FolderSink(out).table(schema.SUMMARY_FILE, pd.DataFrame(rows))
    FolderSink(out).json(schema.RUN_FILE, {"photoelastic": "0", "inputs": [f"{EVIL}.png"],
                                           "config": {"note": EVIL}})


def test_untrusted_strings_are_escaped(tmp_path):
    _fake_run(tmp_path, ["ok_frame", EVIL])
    html = build_report(tmp_path).read_text()
    assert EVIL not in html                      # no raw markup from names, errors or config
    assert "&lt;img src=x onerror=alert(1)&gt;" in html
    # every <img> is ours: an alt text and an embedded PNG (plot) or JPEG (thumbnail), nothing else
    imgs = re.findall(r"<img [^>]*>", html)
    ours = [i for i in imgs if re.fullmatch(
        r'<img alt="[^"<>]*" src="data:image/(png|jpeg);base64,[A-Za-z0-9+/=]+">', i)]
    assert imgs and ours == imgs
    assert html.count('alt="overlay of ') == 2    # the two thumbnails, the evil name escaped


def test_report_is_self_contained_and_lists_failures(tmp_path):
    _fake_run(tmp_path, ["a", "b"])
    html = build_report(tmp_path).read_text()
    assert "data:image/jpeg;base64," in html
    assert not re.search(r'(src|href)="(https?:)?//', html)  # nothing fetched from elsewhere
    assert "<h2>Failures</h2>" in html and "cannot decode" in html
    assert "data:image/png;base64," in html and "<svg" not in html   # matplotlib PNGs
    assert 'href="a/overlay.png"' in html        # thumbnails link to the full overlays


def test_report_shows_only_what_the_frame_json_lists(tmp_path):
    # an overlay and tables of an earlier run (or of a run killed mid-frame) lying in the
    # folder are not this run's: a frame.json that does not list them keeps them out
    _fake_run(tmp_path, ["a", "b"])
    for name in ("a", "b"):
        info = json.loads((tmp_path / name / schema.FRAME_FILE).read_text())
        info["outputs"] = [schema.DISKS_FILE] if name == "a" else []
        FolderSink(tmp_path / name).json(schema.FRAME_FILE, info)
    html = build_report(tmp_path).read_text()
    assert "data:image/jpeg;base64," not in html and html.count("no overlay") == 2
    assert "per-disk G^2" in html            # frame a lists its disks table
    assert "P anisotropy" not in html        # no frame lists a fabric table


def test_report_of_frames_named_like_numbers(tmp_path):
    # summary.csv read "0001" back as the number 1: folder 1/ was looked for, no overlay
    _fake_run(tmp_path, ["0001", "0002"])
    html = build_report(tmp_path).read_text()
    assert "no overlay" not in html and html.count("data:image/jpeg;base64,") == 2
    assert "0001 (ok)" in html


@pytest.mark.parametrize("vals", [[1e308, -1e308], [1.0, 1.0 + 1e-15],
                                  [1e-300, 1.0000000000000002e-300], [3.0], [np.nan, np.inf]])
def test_plots_of_extreme_or_flat_values(vals):
    # np.histogram refused "too many bins" and line charts wrote cy="nan" (the report
    # of a folder with such a g2 column exited with a traceback); warnings are errors here
    from photoelastic.output import plots
    v = np.array(vals)
    figs = [plots.histograms({"a": v}, xlabel="x"), plots.distribution(v, symbol="f"),
            plots.time_series(["a", "b"], {"y": {"s": np.resize(v, 2)}}),
            plots.skills({"straight": {"1": v}})]
    for fig in figs:
        if fig is not None:
            assert plots.png_uri(fig).startswith("data:image/png;base64,")
    assert figs[0] is not None or not np.isfinite(v).any()


def test_many_frames_embed_a_bounded_number_of_thumbnails(tmp_path, monkeypatch):
    from photoelastic.output import report as report
    monkeypatch.setattr(report, "MAX_THUMBS", 2)
    _fake_run(tmp_path, ["a", "b", "c", "d"])
    html = build_report(tmp_path).read_text()
    assert html.count("data:image/jpeg;base64,") == 2
    assert 'href="d/overlay.png">overlay</a>' in html and "first 2 of 4" in html


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


@pytest.mark.browser
def test_report_renders_with_its_images_in_headless_chromium(tmp_path):
    exe = _chromium()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is required in CI (.ci/run installs it)")
        pytest.skip("no Chromium on this machine")
    # a frame name that would run script if any user string reached the DOM unescaped
    pwn = "<img src=x onerror=\"document.body.setAttribute('data-pwned','1')\">"
    _fake_run(tmp_path, ["a", "b", pwn])
    page = build_report(tmp_path)
    n_img = page.read_text().count("<img ")
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
           "--virtual-time-budget=5000", "--dump-dom", page.as_uri()]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    m = re.search(r'data-images="(\d+)/(\d+)"', res.stdout)
    assert m, "the page's load handler did not run"
    # the three thumbnails and every plot decoded (at least the G^2 distribution, the regime
    # map, the time series and the skill plot)
    assert int(m.group(2)) == n_img >= 3 + 4 and m.group(1) == m.group(2)
    assert "photoelastic run report" in res.stdout and 'data-pwned="1"' not in res.stdout


def test_skill_axis_keeps_an_outlier_without_flattening_the_rest():
    # a frame at skill -12.8 squashed every other frame onto one pixel row of a linear axis
    from photoelastic.output import plots
    fig = plots.skills({"straight": {"1": np.array([0.2, 0.6, -12.8, 0.4])}})
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    assert ax.get_yscale() == "symlog" and lo < -12.8 and hi >= 1.0   # the outlier is drawn
    to_px = ax.transData.transform
    height = ax.bbox.height
    # 0.2 and 0.6 sit on the linear part: >= 1/10 of the axes apart (1/33 on a linear axis
    # spanning -12.8..0.6 would be ~1/33)
    assert abs(to_px((0, 0.6))[1] - to_px((0, 0.2))[1]) > height / 10
    assert "-10" in [t.get_text() for t in ax.get_yticklabels()]    # real tick labels


def test_report_plots_chain_departures_against_the_prediction(tmp_path):
    _fake_run(tmp_path, ["a", "b", "c"])
    deps = {"a": [(30.0, 35.0), (-30.0, -20.0)], "b": [(10.0, None), (-40.0, -45.0)]}
    for name, pairs in deps.items():
        FolderSink(tmp_path / name).json(schema.SCORE_FILE, {"scored": True, "departures": [
            {"load": 0, "side": "+" if p > 0 else "-", "predicted_deg": p, "observed_deg": o}
            for p, o in pairs]})
        info = json.loads((tmp_path / name / schema.FRAME_FILE).read_text())
        info["outputs"].append(schema.SCORE_FILE)
        (tmp_path / name / schema.FRAME_FILE).write_text(json.dumps(info))
    html = build_report(tmp_path).read_text()
    # three pairs with both angles (one has no observed chain); their correlation with the
    # sides folded (pairs are matched by side, so signed angles correlate by construction)
    r = np.corrcoef([30.0, 30.0, 40.0], [35.0, 20.0, 45.0])[0, 1]
    assert f"(n = 3, r = {r:.2f})" in html
    signed = np.corrcoef([30.0, -30.0, -40.0], [35.0, -20.0, -45.0])[0, 1]
    assert f"r = {signed:.2f}" not in html
    from photoelastic.output import plots
    fig = plots.departures(np.array([30.0, -30.0, 10.0, -40.0]),
                           np.array([35.0, -20.0, np.nan, -45.0]))
    assert len(fig.axes[0].collections[0].get_offsets()) == 3   # the pair without a chain is out


def _scored_summary(skills, *, f1_null=0.5, scored=None):
    """summary.csv rows with score columns: skills[frame][null] at w = 1 (and 0.5)."""
    rows = []
    for k, by_null in enumerate(skills):
        ok = True if scored is None else scored[k]
        row = {"frame": f"f{k}", "status": "ok", "score_scored": ok,
               "score_reason": None if ok else "no observed chain"}
        if ok:
            for w in ("0.5", "1"):
                row[f"score_f1_w{w}"] = 0.6
                for null in ("straight", "fixed30", "random_walk"):
                    row[f"score_{null}_f1_w{w}"] = f1_null
                    row[f"score_skill_{null}_w{w}"] = by_null.get(null)
                vals = [v for v in by_null.values() if v is not None]
                row[f"score_skill_best_null_w{w}"] = min(vals) if vals else None
        rows.append(row)
    return pd.DataFrame(rows)


def test_verdict_counts_the_frames_where_every_null_is_beaten():
    from photoelastic.output.verdict import verdict
    win = {"straight": 0.5, "fixed30": 0.2, "random_walk": 0.1}
    lose = {"straight": 0.5, "fixed30": -0.3, "random_walk": 0.1}
    words = verdict(_scored_summary([win, win, lose]))
    assert words.startswith("The prediction beats every null") and "on 2 of 3 scored frames" \
        in words and "median skill against the best null is +0.10" in words
    words = verdict(_scored_summary([lose, lose]))
    assert words.startswith("No skill:") and "on 0 of 2 scored frames" in words
    assert "-0.30" in words and "below 0" in words
    words = verdict(_scored_summary([win, lose], scored=[True, False]))
    assert "on 1 of 1 scored frame;" in words and "1 frame(s) not scored (no observed chain: 1)" \
        in words
    assert verdict(_scored_summary([win], scored=[False])).startswith("Not scored: none of the 1")
    assert verdict(pd.DataFrame({"frame": ["a"]})).startswith("Not scored: no frame has a score")


def test_skill_table_explains_its_dashes_by_cause():
    from photoelastic.output.verdict import dash_note
    summ = _scored_summary([{"straight": None, "fixed30": 0.1, "random_walk": 0.2},
                            {"straight": 0.3}], scored=[True, False])
    summ.loc[0, "score_straight_f1_w1"] = 1.0          # the straight null was perfect at w = 1
    cols = [c for c in summ.columns if c.startswith("score_skill_")]
    note = dash_note(summ, cols)
    # frame 0: straight at w = 0.5 has F1_null 0.5 and no skill (undefined); at w = 1 the
    # null is perfect; frame 1: every skill column (8) is empty because it was not scored
    assert "perfectly" in note and "(1 cell)" in note
    assert "not scored (score_reason says why) (8 cells)" in note


def test_time_series_axis_is_the_frame_names_or_their_times():
    from photoelastic.output import plots
    names = [f"frame_{k:04d}" for k in range(30)]
    fig = plots.time_series(names, {"z": {"z": np.linspace(3, 4, 30)}})
    ticks = [t.get_text() for t in fig.axes[-1].get_xticklabels()]
    assert 2 <= len(ticks) <= plots.MAX_TICK_LABELS and set(ticks) <= set(names)
    assert ticks[0] == "frame_0000"
    fig = plots.time_series(["a", "b", "c"], {"z": {"z": np.ones(3)}},
                            times=np.array([0.0, 0.5, 1.0]))
    assert fig.axes[-1].get_xlabel() == "time, s"
    assert plots.time_series(["only"], {"z": {"z": np.ones(1)}}) is None


def test_a_one_frame_run_shows_its_values_not_an_axis(tmp_path):
    _fake_run(tmp_path, ["solo", "failed"])
    summ = pd.read_csv(tmp_path / schema.SUMMARY_FILE).iloc[:1]
    FolderSink(tmp_path).table(schema.SUMMARY_FILE, summ)
    html = build_report(tmp_path).read_text()
    assert "<figcaption>time series" not in html and "one frame: its values" in html
    assert "mean coordination z: z</td><td class=\"num\">3.1</td>" in html


def test_frame_names_that_look_like_mathtext_or_lack_glyphs_plot_quietly(tmp_path):
    # "$x^$" is a mathtext error, "\x1b" and CJK have no glyph in the default font (a warning)
    names = ["$x^$", "a\x1bb", "\u5e27_1", "plain"]
    _fake_run(tmp_path, names)
    html = build_report(tmp_path).read_text()
    assert "time series over 4 frames" in html
    from photoelastic.output.plots import label
    assert label("$5") == r"\$5" and label("a\x1bb") == "a?b" and label("x" * 40).endswith("\u2026")


def test_regime_map_colours_each_disk_by_its_regime():
    from photoelastic.output import plots
    reg = ["hyperbolic", "hyperbolic", "elliptic", "rattler", "nan"]
    fig = plots.regime_map(np.arange(5) * 10.0, np.zeros(5), np.full(5, 4.0), reg)
    coll = fig.axes[0].collections[0]
    assert len(coll.get_offsets()) == 5
    want = [plots.REGIME_COLOURS[k] for k in ("hyperbolic", "hyperbolic", "elliptic", "rattler",
                                              "no P")]
    from matplotlib.colors import to_rgba
    assert [tuple(c) for c in coll.get_facecolors()] == [to_rgba(c) for c in want]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["hyperbolic (2)", "elliptic (1)", "rattler (1)", "no P (1)"]
    assert fig.axes[0].yaxis_inverted()                 # image rows grow downwards


def test_chain_length_histogram_and_log_distribution():
    from photoelastic.output import plots
    fig = plots.chain_lengths(np.array([3, 3, 5, 8, 3]))
    bars = fig.axes[0].patches
    assert [(round(b.get_x() + b.get_width() / 2), b.get_height()) for b in bars] == \
        [(3, 3), (5, 1), (8, 1)]
    f = np.random.default_rng(1).exponential(1.0, 2000)
    ax = plots.distribution(f, symbol="f").axes[0]
    assert ax.get_xscale() == ax.get_yscale() == "log"
    x, dens = ax.lines[0].get_data()
    # an exponential's density is exp(-x) in units of the mean: within 25 % at x ~ 1
    # (2000 samples, ~150 per log bin there)
    k = np.argmin(abs(np.log(x)))
    assert dens[k] == pytest.approx(np.exp(-x[k]), rel=0.25)


def test_force_distribution_is_preferred_to_g2_when_forces_were_written(tmp_path):
    _fake_run(tmp_path, ["a", "b"])
    html = build_report(tmp_path).read_text()
    assert "per-disk G^2 distribution" in html and "contact force distribution" not in html
    s = FolderSink(tmp_path / "a")
    s.table(schema.FORCES_FILE, pd.DataFrame({schema.I: [0, 0, 1], schema.J: [1, -1, -2],
                                              schema.FN: [0.5, 1.0, 2.0],
                                              schema.FT: [0.0, 0.0, 0.0]}))
    info = json.loads((tmp_path / "a" / schema.FRAME_FILE).read_text())
    info["outputs"].append(schema.FORCES_FILE)
    s.json(schema.FRAME_FILE, info)
    html = build_report(tmp_path).read_text()
    assert "contact force distribution P(f / &lt;f&gt;)" in html and "G^2 distribution" not in html


def test_time_series_of_frames_with_times_in_their_names_is_drawn_against_time(tmp_path):
    _fake_run(tmp_path, ["run_t0.5", "run_t1.5", "run_t2.0"])
    html = build_report(tmp_path).read_text()
    assert "time series over 3 frames, against their times" in html
    _fake_run(tmp_path / "b", ["run_t0.5", "frame_2", "run_t2.0"])   # one frame without a time
    assert "time series over 3 frames, against frame names" in build_report(tmp_path / "b") \
        .read_text()
