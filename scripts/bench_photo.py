"""Benchmarks and real-frame overlays for photo (G^2), calibration and chains.

    python scripts/bench_photo.py timing        # disk_g2 speed, 500 disks on 4 MP
    python scripts/bench_photo.py calibration   # linear range, plateau and 1/R law per radius
    python scripts/bench_photo.py real [--out /tmp]   # overlays of disk G^2 and chains
    python scripts/bench_photo.py planted       # chain recovery on planted synthetic scenes

Figures are measured in one run on this machine; compare ratios, not absolute times.
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from photoelastic import calibrate, chains, photo, schema
from photoelastic.photo import render_diametric

log = logging.getLogger("bench_photo")
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


# --------------------------------------------------------------------------------
# timing
# --------------------------------------------------------------------------------

def bench_timing(repeats: int = 5) -> None:
    rng = np.random.default_rng(0)
    g = rng.random((2000, 2000)).astype(np.float32)
    for radii in ((20.0, 28.0), (40.0, 56.0)):
        n = 500
        d = np.column_stack([rng.uniform(0, 2000, n), rng.uniform(0, 2000, n),
                             rng.choice(radii, n) + rng.uniform(-0.5, 0.5, n)])
        photo.disk_g2(g, d)
        t = time.perf_counter()
        for _ in range(repeats):
            photo.disk_g2(g, d)
        dt = (time.perf_counter() - t) / repeats
        t = time.perf_counter()
        photo.g2_map(g)
        tg = time.perf_counter() - t
        print(f"disk_g2: 500 disks r={radii} on 2000x2000: {dt * 1e3:.1f} ms "
              f"(g2_map of the frame: {tg * 1e3:.1f} ms)")


# --------------------------------------------------------------------------------
# calibration
# --------------------------------------------------------------------------------

def diametric_g2(load: float, *, radius_px: float, stencil: str, rim: float,
                 blur_sigma: float, polarity: str, supersample: int) -> float:
    """Disk G^2 of one rendered diametric disk (the calibration's own measurement)."""
    img = render_diametric(load, radius_px=radius_px, blur_sigma=blur_sigma,
                           polarity=polarity, supersample=supersample)
    c = (img.shape[0] - 1) / 2.0
    g2 = photo.g2_map(img, stencil=stencil)
    return float(photo.disk_g2(g2, np.array([[c, c, radius_px]]), rim=rim)[0])


def bench_calibration() -> None:
    print("R px | blur | linear range (centre fringe orders) | plateau order | c R "
          "| max |err| curve / linear inside the range")
    for r in (20.0, 28.0, 50.0, 70.0):
        for blur in (0.5, 1.0):
            cal = calibrate(f_sigma=None, radius_px=r, px_per_m=None, blur_sigma=blur)
            o, g = np.asarray(cal.orders), np.asarray(cal.g2)
            lo = o[np.flatnonzero(g == cal.linear_min_g2)[0]]
            hi = o[np.flatnonzero(g == cal.linear_max_g2)[0]]
            peak = o[np.argmax(g)]
            errs_c, errs_l = [], []
            for order in np.geomspace(lo, hi, 9) * 1.03:
                a = order * np.pi / 4
                v = diametric_g2(a, radius_px=r, stencil=cal.stencil, rim=cal.rim,
                                 blur_sigma=blur, polarity="dark",
                                 supersample=cal.supersample)
                want = a / cal.load_slope
                errs_c.append(abs(cal.force(v) / want - 1))
                errs_l.append(abs(cal.force(v, method="linear") / want - 1))
            print(f"{r:5.0f} | {blur:4.1f} | {lo:5.2f} .. {hi:5.2f} | {peak:5.2f} | "
                  f"{r / cal.load_slope:.3f} | {max(errs_c) * 100:4.1f} % / "
                  f"{max(errs_l) * 100:4.1f} %")


# --------------------------------------------------------------------------------
# real frames
# --------------------------------------------------------------------------------

def geometric_contacts(disks: pd.DataFrame, tol: float) -> pd.DataFrame:
    """Disk pairs whose surface gap is below tol px (a stand-in when contacts is absent)."""
    xy = disks[[schema.X, schema.Y]].to_numpy(float)
    r = disks[schema.R].to_numpy(float)
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) - r[:, None] - r[None]
    i, j = np.nonzero(np.triu(d < tol, 1))
    t = r[i] / (r[i] + r[j])
    p = xy[i] + (xy[j] - xy[i]) * t[:, None]
    ids = disks[schema.ID].to_numpy()
    return pd.DataFrame({schema.I: ids[i], schema.J: ids[j], schema.X: p[:, 0],
                         schema.Y: p[:, 1], schema.KIND: schema.KIND_DISK, schema.GAP: d[i, j]})


def find_contacts(disks, fringe, g2):
    try:
        from photoelastic import find_contacts as fc
        c = fc(disks, fringe, g2=g2, gap_tol=0.05)
        return c[c[schema.J] >= 0].reset_index(drop=True)
    except Exception as exc:  # the contacts module is another helper's, may be in flux
        log.warning("contacts.find_contacts failed (%s): geometric contacts + G^2 validation",
                    exc)
        c = geometric_contacts(disks, 0.05 * 2 * disks[schema.R].mean())
        c = photo.contact_columns(c, disks, g2)
        c[schema.VALID] = c[schema.G2] > np.nanmedian(disks[schema.G2])
        return c


def draw(fringe, disks, contacts, chain_tables, path, *, title=""):
    g = np.clip(fringe / max(np.percentile(fringe, 99.5), 1e-6), 0, 1)
    img = cv2.cvtColor((g * 180).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    v = disks[schema.G2].to_numpy(float)
    fin = np.isfinite(v)
    lo, hi = (np.percentile(v[fin], [5, 95]) if fin.any() else (0, 1))
    cmap = cv2.applyColorMap(np.clip((v - lo) / max(hi - lo, 1e-12) * 255, 0, 255)
                             .astype(np.uint8).reshape(-1, 1), cv2.COLORMAP_VIRIDIS)[:, 0]
    s = 16
    ov = img.copy()
    for (_, d), col in zip(disks.iterrows(), cmap):
        c = (int(round(d[schema.X] * s)), int(round(d[schema.Y] * s)))
        cv2.circle(ov, c, int(d[schema.R] * 0.35 * s), tuple(int(q) for q in col), -1,
                   cv2.LINE_AA, shift=4)
    img = cv2.addWeighted(ov, 0.6, img, 0.4, 0)
    for _, d in disks.iterrows():
        c = (int(round(d[schema.X] * s)), int(round(d[schema.Y] * s)))
        sat = bool(d.get(schema.SATURATED, False))
        cv2.circle(img, c, int(d[schema.R] * s), (0, 0, 255) if sat else (120, 120, 120),
                   3 if sat else 1, cv2.LINE_AA, shift=4)
    if contacts is not None and len(contacts):
        for _, c in contacts[contacts[schema.VALID].astype(bool)].iterrows():
            cv2.circle(img, (int(c[schema.X] * s), int(c[schema.Y] * s)), 3 * s, (0, 200, 0), -1,
                       cv2.LINE_AA, shift=4)
    colours = [(255, 255, 0), (0, 165, 255), (255, 0, 255)]
    for tab, col in zip(chain_tables, colours):
        if tab is None or not len(tab):
            continue
        for _, ch in tab.sort_values([schema.CHAIN, schema.ORDER]).groupby(schema.CHAIN):
            pts = np.round(ch[[schema.X, schema.Y]].to_numpy() * s).astype(np.int32)
            cv2.polylines(img, [pts], False, col, 3, cv2.LINE_AA, shift=4)
    if title:
        cv2.putText(img, title, (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
    cv2.imwrite(str(path), img)
    return path


def real_pegs(out: Path) -> None:
    im = cv2.imread(str(REAL / "pegs-step09" / "pegs2-Step09-0001.tif"))
    fringe = im[:, :, 1].astype(np.float32) / 255.0
    cen = np.loadtxt(REAL / "pegs-step09" / "pegs2-Step09-0001_centers.txt", delimiter=",")
    disks = pd.DataFrame({schema.ID: np.arange(len(cen)), schema.X: cen[:, 0] - 1,
                          schema.Y: cen[:, 1] - 1, schema.R: cen[:, 2]})
    g2 = photo.g2_map(fringe)
    classes = [calibrate(f_sigma=None, radius_px=r, px_per_m=None) for r in (51.0, 70.0)]
    i0 = photo.fringe_amplitude(fringe, disks)
    disks = photo.disk_columns(disks, g2, calibration=classes, i0=i0, fringe=fringe)
    disks["k"] = photo.disk_wavenumber(fringe, disks, g2=g2, noise=None)
    contacts = find_contacts(disks, fringe, g2)
    net = chains.network_chains(disks, contacts, k=0.0)
    print(f"pegs-step09: i0 = {i0:.2f}")
    # the piston pushes down on the top row: one load per top-row disk
    top = disks[disks[schema.Y] < disks[schema.Y].min() + 0.5 * disks[schema.R].max()]
    loads = pd.DataFrame({schema.LOAD: np.arange(len(top)), schema.X: top[schema.X],
                          schema.Y: top[schema.Y] - top[schema.R], schema.FX: 0.0,
                          schema.FY: 1.0, schema.DISK: top[schema.ID]})
    obs = chains.observed_chains(disks, contacts, loads, k=0.0)
    ridge = chains.ridge_chains(g2, loads, disk_scale=2 * float(disks[schema.R].median()),
                                disks=disks)
    print(f"pegs-step09: {len(disks)} disks, {int(contacts[schema.VALID].sum())}/{len(contacts)} "
          f"valid contacts, saturated {int(disks[schema.SATURATED].sum())}, "
          f"{net[schema.CHAIN].nunique() if len(net) else 0} network chains, "
          f"{obs[schema.CHAIN].nunique() if len(obs) else 0} load chains, "
          f"{ridge[schema.CHAIN].nunique() if len(ridge) else 0} ridge chains")
    print(disks[[schema.ID, schema.X, schema.Y, schema.R, schema.G2, schema.FORCE,
                 schema.SATURATED, "k"]].round(5).to_string())
    draw(fringe, disks, contacts, [net], out / "pegs_network.png",
         title="pegs-step09: disk G^2 (fill), valid contacts, network chains")
    draw(fringe, disks, contacts, [obs, ridge], out / "pegs_loads.png",
         title="pegs-step09: chains from top loads (cyan: network, orange: ridge)")


def hough_disks(img8: np.ndarray, radius_range, *, min_dist, param2) -> pd.DataFrame:
    """cv2.HoughCircles stand-in for detect.disks on frames it does not handle yet."""
    c = cv2.HoughCircles(cv2.GaussianBlur(img8, (0, 0), 1.5), cv2.HOUGH_GRADIENT, dp=1,
                         minDist=min_dist, param1=60, param2=param2,
                         minRadius=int(radius_range[0]), maxRadius=int(radius_range[1]))
    c = np.zeros((0, 3)) if c is None else c[0]
    return pd.DataFrame({schema.ID: np.arange(len(c)), schema.X: c[:, 0], schema.Y: c[:, 1],
                         schema.R: c[:, 2]})


def real_detected(out: Path, name: str, path: Path, radius_range, polarity: str, *,
                  min_dist, param2, k=0.5, rim=0.1, detector="hough") -> None:
    im = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    grey8 = im if im.ndim == 2 else cv2.cvtColor(im, cv2.COLOR_BGR2GRAY)
    fringe = grey8.astype(np.float32) / 255.0
    if detector == "detect":
        from photoelastic import detect

        disks = detect.disks(fringe, radius_range=radius_range, polarity="auto")
    else:
        disks = hough_disks(grey8, radius_range, min_dist=min_dist, param2=param2)
    name = f"{name}_{detector}"
    g2 = photo.g2_map(fringe)
    i0 = photo.fringe_amplitude(fringe, disks)
    radii = sorted({float(np.round(r, 0)) for r in np.percentile(disks[schema.R], [25, 75])})
    classes = [calibrate(f_sigma=None, radius_px=r, px_per_m=None, polarity=polarity)
               for r in radii]
    disks = photo.disk_columns(disks, g2, calibration=classes, rim=rim, i0=i0, fringe=fringe)
    disks["k"] = photo.disk_wavenumber(fringe, disks, rim=rim, g2=g2, noise=None)
    print(f"{name}: noise sigma {photo.noise_sigma(fringe):.4f}, wavenumber percentiles "
          f"10/50/90/99 {np.round(np.nanpercentile(disks['k'], [10, 50, 90, 99]), 3)}, "
          f"limit {[round(c.linear_max_wavenumber, 3) for c in classes]}")
    print(f"{name}: g2 / i0^2 percentiles 10/50/90/99: "
          f"{np.round(np.nanpercentile(disks[schema.G2] / i0 ** 2, [10, 50, 90, 99]), 5)}, "
          f"linear_max_g2 {[round(c.linear_max_g2, 5) for c in classes]}")
    contacts = find_contacts(disks, fringe, g2)
    net = chains.network_chains(disks, contacts, k=k)
    print(f"{name}: {len(disks)} disks, i0 = {i0:.2f}, "
          f"{int(contacts[schema.VALID].sum())}/{len(contacts)} valid contacts, saturated "
          f"{int(disks[schema.SATURATED].sum())}, "
          f"{net[schema.CHAIN].nunique() if len(net) else 0} network chains (k = {k})")
    draw(fringe, disks, contacts, [net], out / f"{name}_network.png",
         title=f"{name}: disk G^2 (fill), red rim = saturated, network chains (k={k})")
    return disks, contacts, net


def bench_real(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    real_pegs(out)
    for det in ("hough", "detect"):
        real_detected(out, "incline", REAL / "incline-flow" / "Rawimg.tif", (15.0, 27.0),
                      "dark", min_dist=26, param2=18, rim=0.2, detector=det)
    real_detected(out, "brightfield", REAL / "brightfield-box" / "image.jpg", (28.0, 45.0),
                  "bright", min_dist=50, param2=22)
    print(f"overlays in {out}")


def bench_planted(seeds=range(1, 13), n: int = 150) -> None:
    """Grain Jaccard of extracted chains with the planted ones (synthetic_images)."""
    import importlib

    from scipy import sparse
    from scipy.sparse.csgraph import connected_components

    # the package re-exports a function named render: take the modules themselves
    render = importlib.import_module("synthetic_images.render")
    scenes = importlib.import_module("synthetic_images.scenes")

    data = []
    for seed in seeds:
        pk, _ = scenes.make_packing("planted", n=n, radii=(20.0, 28.0), rng=seed)
        img = render.render(pk, render.RenderOptions(layout="paired", noise=0.02,
                                                      f_sigma=500.0), rng=seed)
        disks = photo.disk_columns(pk.disks[[schema.ID, schema.X, schema.Y, schema.R]],
                                   photo.g2_map(img.fringe))
        data.append((pk, disks))

    def connected(pk, members):
        c = pk.contacts[pk.contacts[schema.J] >= 0]
        idx = {m: k for k, m in enumerate(sorted(members))}
        e = [(idx[a], idx[b]) for a, b in zip(c[schema.I], c[schema.J]) if a in idx and b in idx]
        a = sparse.coo_matrix((np.ones(len(e)), ([p for p, _ in e], [q for _, q in e])),
                              shape=(len(idx), len(idx)))
        return connected_components(a, directed=False)[0] == 1

    n_conn = sum(connected(pk, set(pk.disks.loc[pk.disks["chain"] == ch, schema.ID])
                           | {int(pk.loads[schema.DISK].iloc[0])})
                 for pk, _ in data for ch in (0, 1))
    print(f"planted scenes n={n}, seeds {list(seeds)}: {2 * len(data)} chains, {n_conn} "
          "connected in the truth contacts (load disk included)")
    for cone, memory in ((45, 1), (60, 3), (90, 3), (100, 5)):
        allj, connj = [], []
        for pk, disks in data:
            out = chains.observed_chains(disks, pk.contacts, pk.loads, cone_deg=cone,
                                         memory=memory)
            d = pk.disks
            for ch in (0, 1):
                truth = set(d.loc[d["chain"] == ch, schema.ID])
                j = max((len(truth & set(g[schema.DISK])) / len(truth | set(g[schema.DISK]))
                         for _, g in out.groupby(schema.CHAIN)), default=0.0)
                allj.append(j)
                if connected(pk, truth | {int(pk.loads[schema.DISK].iloc[0])}):
                    connj.append(j)
        allj, connj = np.array(allj), np.array(connj)
        print(f"cone {cone:3d} memory {memory}: Jaccard mean {allj.mean():.2f} "
              f"(>= 0.9: {(allj >= 0.9).sum()}/{len(allj)}); connected chains only "
              f"{connj.mean():.2f} ({(connj >= 0.9).sum()}/{len(connj)})")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["timing", "calibration", "real", "planted", "all"])
    ap.add_argument("--out", type=Path, default=Path("/tmp/photo_overlays"))
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if a.what in ("timing", "all"):
        bench_timing()
    if a.what in ("calibration", "all"):
        bench_calibration()
    if a.what in ("real", "all"):
        bench_real(a.out)
    if a.what in ("planted", "all"):
        bench_planted()


if __name__ == "__main__":
    main()
