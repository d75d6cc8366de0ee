#!/usr/bin/env python
r"""Benchmark: our per-disk force fit side by side with pepe-granular's ``forceOptimize``.

Issue 22. The same single-disk cases are fitted by both tools, given the true contact angles:

- cases: disks of ``synthetic_images.physical.physical_scene`` mechanical scenes (static
  equilibrium, point load, 5 % gaussian noise, dark field, f_sigma 100 N/m; by default 10^4
  px/m and radii 20 and 28 px, ``--radii`` and ``--px-per-m`` for larger disks), each with its
  true contact (and load) angles and its true normal and tangential forces, on two grounds:
  ``ours``: the disk's patch of our renderer's frame (``synthetic_images.render``: Flamant with
  a capped singularity, 1 px PSF blur, 3 % extinction, 5 % noise, 8 bit);
  ``pepe``: the same disk and forces rendered by pepe's own forward model
  (``pepe.simulate.genSyntheticResponse``: Flamant, no blur, no cap) plus 5 % gaussian noise
  clipped to [0, 1] (its home ground);
- pepe: ``pepe.analysis.forceOptimize`` started within 40 % of the true forces (each of the
  normal and tangential components times a uniform factor in [0.6, 1.4]), the contact angles
  held at the truth, no force added or removed, force-balance weight 0, Nelder-Mead with its
  default 300 evaluations; and again from the start of pepe's own synthetic force-solve test
  (0.1 N on every contact, alpha 0), and from its pipeline's own guess (``initialForceSolve``:
  G^2 calibration shared out by contact G^2, alpha 0; the calibration, once per radius, is not
  timed), which know nothing of the forces. On our ground it is
  handed the fringe channel mapped back to its [0, 1] intensity scale with the renderer's known
  extinction (pepe fits no gain or offset);
- ours: ``photoelastic.contacts.forcefit.fit_disks`` (what ``photoelastic.forces.contact_forces``
  runs), blind start, its defaults (blur 1 px, cap 1.5 px, mu 1), one disk per call; also all
  disks of a ground in one batched call; and, to tell the start from the model, given pepe's
  start within 40 % of the truth as well (``fit_disks(start=...)``: the lower minimum of the
  blind fit and the fit from that start).

Reported per ground and tool: median and max time per disk, the median relative error of the
normal forces of the contacts carrying >= 10 % of the scene's mean contact force, and the median
tangential error |ft - ft_true| / fn_true over the same contacts. Every worker runs on one
thread (OMP / OpenBLAS / MKL / numba threads = 1).

The two packages never share an environment. pepe lives in a benchmark-only venv, never in
the project's: pepe-granular declares no dependencies, so install what its imports need::

    python3 -m venv /work/pepe-env
    /work/pepe-env/bin/pip install pepe-granular numpy scipy numba lmfit \
        opencv-contrib-python-headless matplotlib scikit-learn scikit-image pillow tqdm \
        alphashape rawpy colour-science

Run (from the repository root, with the project's venv)::

    .venv/bin/python scripts/bench_forces_pepe.py --pepe-python /work/pepe-env/bin/python \
        [--cases 12] [--out DIR] [--json results.json]

It runs three steps as subprocesses: ``--worker make`` (the project's interpreter: scenes,
cases as .npz), ``--worker pepe`` (the pepe interpreter: its home-ground images and its fits;
the only code that imports pepe), ``--worker ours`` (the project's interpreter: our fits), then
prints the table.

Conventions (checked against pepe's forward model to 5e-7 in intensity): pepe's contact angle
beta = pi/2 - phi (phi the polar angle, x right, y down), its force magnitude f and direction
alpha give fn = f cos(alpha), ft = -f sin(alpha) (ft along (-uy, ux), u from the centre to the
contact), forces in newtons from fSigma (N/m) and pxPerMeter; its centre is (row, col), its
radius is truncated to an integer. Our fit gives fringe-px, times f_sigma / px_per_m = N.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve()
#: one thread per worker, both tools
THREADS = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                            "NUMBA_NUM_THREADS")}
#: scenes the cases come from: (mu, z, load, boundary) of scripts/bench_physical_chains.py
SCENES = ((0.5, "over", "point", "box"), (0.3, "iso", "point", "box"))
#: px around the disk radius in a case's patch
PAD = 12
GROUNDS = ("ours", "pepe")


# --------------------------------------------------------------------------- step (a)
def _make(out: Path, cases: int, seed: int, n: int, radii: tuple[float, ...],
          px_per_m: float) -> None:
    """Cases from our mechanical scenes: one .npz per disk (project's venv)."""
    sys.path.insert(0, str(HERE.parent))
    import bench_physical_chains as bpc

    from photoelastic import schema as S
    from synthetic_images import RenderOptions
    from synthetic_images.physical import physical_scene
    from synthetic_images.render import disk_loads

    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    per_scene = [cases // len(SCENES) + (k < cases % len(SCENES)) for k in range(len(SCENES))]
    k_case = 0
    for s, ((mu, z, load, bound), want) in enumerate(zip(SCENES, per_scene)):
        kw = bpc._kwargs(mu, z, load, bound, n)
        opts = RenderOptions(noise=kw.pop("noise"), polarity="dark", px_per_m=px_per_m)
        kw["render_options"] = opts
        kw["radii"] = radii
        sc = None
        for attempt in range(6):
            try:
                sc = physical_scene(seed + 1000 * s + attempt, **kw)
                break
            except ValueError:
                continue
        if sc is None:
            raise SystemExit(f"scene {s}: no packing carried the load")
        frame = sc.rendered.images["frame"]
        green = frame[..., 1].astype(np.float64) / 255.0
        d = sc.packing.disks
        c = sc.packing.contacts
        ci = d.set_index(S.ID).loc[c[S.I], [S.X, S.Y]].to_numpy(float)
        u = c[[S.X, S.Y]].to_numpy(float) - ci
        u /= np.hypot(u[:, 0], u[:, 1])[:, None]
        mean_fn = float((-(c[[S.FX, S.FY]].to_numpy(float) * u).sum(1)).mean())
        loads = disk_loads(sc.packing)
        h, w = green.shape
        ok = []
        for q in range(len(d)):
            x, y, r = (float(d[col].iloc[q]) for col in (S.X, S.Y, S.R))
            a, f = loads[q]
            big = np.hypot(f[:, 0], f[:, 1]).max() if len(a) else 0.0
            inside = (x - r - PAD >= 0 and y - r - PAD >= 0 and x + r + PAD < w
                      and y + r + PAD < h)
            if len(a) >= 2 and big >= mean_fn and inside:
                ok.append(q)
        pick = rng.choice(ok, size=min(want, len(ok)), replace=False)
        for q in sorted(int(v) for v in pick):
            x, y, r = (float(d[col].iloc[q]) for col in (S.X, S.Y, S.R))
            a, f = loads[q]
            ux, uy = np.cos(a), np.sin(a)
            fn = -(f[:, 0] * ux + f[:, 1] * uy)
            ft = f[:, 0] * -uy + f[:, 1] * ux
            half = int(np.ceil(r)) + PAD
            ix, iy = int(round(x)), int(round(y))
            raw = green[iy - half:iy + half + 1, ix - half:ix + half + 1]
            ext = opts.extinction
            start = rng.uniform(0.6, 1.4, size=(len(a), 2))
            np.savez(out / f"case{k_case:03d}.npz", raw=raw,
                     pepe_scale=np.clip((raw - ext) / (1.0 - ext), 0.0, 1.0),
                     cx=x - (ix - half), cy=y - (iy - half), r=r, phi=a, fn=fn, ft=ft,
                     fn0=fn * start[:, 0], ft0=ft * start[:, 1], mean_fn=mean_fn,
                     f_sigma=opts.f_sigma, px_per_m=opts.px_per_m, noise=opts.noise,
                     seed=seed + k_case, scene=s, disk=int(d[S.ID].iloc[q]),
                     scene_desc=f"mu {mu} {z} {load} {bound}, n {n}, {px_per_m:g} px/m")
            k_case += 1
    print(f"make: {k_case} cases in {out}", flush=True)


# --------------------------------------------------------------------------- step (b)
def _pepe(out: Path, maxevals: int, method: str, use: tuple[str, ...]) -> None:
    """Home-ground images and forceOptimize fits, with pepe (its venv only)."""
    import warnings

    warnings.filterwarnings("ignore")
    import pepe
    from pepe.analysis import forceOptimize, g2ForceCalibration, initialForceSolve
    from pepe.simulate import genSyntheticResponse

    files = sorted(out.glob("case*.npz"))
    version = getattr(pepe, "__version__", None)
    if version is None:
        from importlib.metadata import version as _v
        version = _v("pepe-granular")

    def to_pepe(phi, fn, ft):
        beta = np.angle(np.exp(1j * (np.pi / 2 - phi)))      # wrapped to (-pi, pi]
        return np.hypot(fn, ft), np.arctan2(-ft, fn), beta

    def solve(img, cz, f0, a0, beta, r, fs, ppm):
        a0 = np.clip(a0, -np.pi / 4, np.pi / 4)
        t0 = time.perf_counter()
        fo, _, ao, res = forceOptimize(
            f0, beta, a0, r, cz, img, fs, ppm, False, parametersToFit=["f", "a"],
            method=method, maxEvals=maxevals, useTolerance=False, forceBounds=(0.0, 5.0),
            alphaBounds=(-np.pi / 4, np.pi / 4), allowAddForces=False, allowRemoveForces=False,
            forceBalanceWeighting=0.0, imageScaleFactor=1)
        dt = time.perf_counter() - t0
        fo, ao = np.asarray(fo, float), np.asarray(ao, float)
        return fo * np.cos(ao), -fo * np.sin(ao), dt, len(res)

    cal: dict[float, float] = {}

    def g2_start(img, cz, phi, r, fs, ppm):
        """The initial guess of pepe's pipeline (G^2 calibration, shared by contact G^2).

        initialForceSolve finds contacts from neighbours: one ghost disk touches the disk at
        each true contact, so its betas are the true ones (matched back by angle); alpha 0."""
        if r not in cal:
            cal[r] = g2ForceCalibration(fs, r, ppm, brightfield=False)
        ghosts = cz[None] + 2.0 * r * np.stack([np.sin(phi), np.cos(phi)], 1)
        centers = np.vstack([cz, ghosts])
        f, _, b = initialForceSolve(img, centers, np.full(len(centers), r), fs, ppm,
                                    contactMaskRadius=0.5 * r,
                                    neighborEvaluations=len(phi) + 1, g2Cal=cal[r])
        want = np.pi / 2 - phi
        got = np.asarray(b[0], float)
        order = [int(np.argmin(np.abs(np.angle(np.exp(1j * (got - w)))))) for w in want]
        return np.asarray(f[0], float)[order], np.zeros(len(phi))

    warm = True
    for p in files:
        z = dict(np.load(p))
        r = float(z["r"])
        fs, ppm = float(z["f_sigma"]), float(z["px_per_m"])
        cz = np.array([float(z["cy"]), float(z["cx"])])            # pepe: (row, col)
        ftrue, atrue, beta = to_pepe(z["phi"], z["fn"], z["ft"])
        f0, a0 = to_pepe(z["phi"], z["fn0"], z["ft0"])[:2]
        home = genSyntheticResponse(ftrue, atrue, beta, fs, r, ppm, False,
                                    imageSize=z["raw"].shape, center=cz)
        g = np.random.default_rng(int(z["seed"]))
        home = np.clip(home + float(z["noise"]) * g.standard_normal(home.shape), 0.0, 1.0)
        if warm:       # numba compiles on the first calls: not timed
            forceOptimize(f0, beta, a0, r, cz, home, fs, ppm, False, maxEvals=5,
                          allowAddForces=False, allowRemoveForces=False)
            g2_start(home, cz, z["phi"], r, fs, ppm)
            warm = False
        if r not in cal:   # the G^2 calibration is made once per radius: not timed
            g2_start(home, cz, z["phi"], r, fs, ppm)
        rec = {"pepe_version": version}
        for ground, img in (("ours", z["pepe_scale"]), ("pepe", home)):
            rec[ground] = {}
            img = np.ascontiguousarray(img, dtype=np.float64)
            for name in use:
                try:
                    t0 = time.perf_counter()
                    if name == "near":
                        fs0, as0 = f0.copy(), a0.copy()
                    elif name == "g2":
                        fs0, as0 = g2_start(img, cz, z["phi"], r, fs, ppm)
                    else:   # the start of pepe's own synthetic force-solve test
                        fs0, as0 = np.full(len(beta), 0.1), np.zeros(len(beta))
                    guess = time.perf_counter() - t0
                    fn, ft, dt, nev = solve(img, cz, fs0, as0, beta, r, fs, ppm)
                    dt += guess
                    rec[ground][name] = {"fn": fn.tolist(), "ft": ft.tolist(), "seconds": dt,
                                         "evaluations": nev}
                except Exception as e:  # noqa: BLE001 - a failed fit is recorded, not fatal
                    rec[ground][name] = {"error": f"{type(e).__name__}: {e}"}
        np.save(p.with_suffix(".home.npy"), home)
        p.with_suffix(".pepe.json").write_text(json.dumps(rec))
        print(f"pepe {p.stem}: " + ", ".join(
            f"{gr}/{v} {rec[gr][v].get('seconds', float('nan')):.2f} s"
            for gr in GROUNDS for v in use), flush=True)


# --------------------------------------------------------------------------- step (c)
def _fit_from(img, z):
    """Our fit given the same start as pepe's (within 40 % of the truth) as well as its blind
    one (``fit_disks(start=...)`` keeps the lower minimum). Returns (fn, ft) in N."""
    from photoelastic.contacts.forcefit import fit_disks

    unit = float(z["f_sigma"]) / float(z["px_per_m"])    # N per fringe-px
    st = np.stack([np.asarray(z["fn0"], float), np.asarray(z["ft0"], float)], -1)[None] / unit
    fits = fit_disks(img, [z["cx"]], [z["cy"]], [z["r"]], z["phi"][None],
                     np.zeros((1, len(z["phi"])), bool), rng=0, start=st)
    return fits.forces[0, :, 0] * unit, fits.forces[0, :, 1] * unit


def _ours(out: Path) -> None:
    """Our fit on the same patches (project's venv)."""
    from photoelastic.contacts.forcefit import fit_disks

    files = sorted(out.glob("case*.npz"))
    cases = [dict(np.load(p)) for p in files]
    homes = [np.load(p.with_suffix(".home.npy")) for p in files]
    variants = {"ours": {}, "ours_blur0": {"blur": 0.0}}
    # warm-up (imports, OpenCV): not timed
    z = cases[0]
    fit_disks(z["raw"], [z["cx"]], [z["cy"]], [z["r"]], z["phi"][None], np.zeros((1, len(z["phi"])),
              bool), rng=0)
    recs: list[dict] = [{} for _ in files]
    batched = {}
    for ground in GROUNDS:
        imgs = [z["raw"] if ground == "ours" else h for z, h in zip(cases, homes)]
        for name, kw in variants.items():
            if ground == "ours" and name != "ours":
                continue
            for k, (z, img) in enumerate(zip(cases, imgs)):
                unit = float(z["f_sigma"]) / float(z["px_per_m"])
                t0 = time.perf_counter()
                fits = fit_disks(img, [z["cx"]], [z["cy"]], [z["r"]], z["phi"][None],
                                 np.zeros((1, len(z["phi"])), bool), rng=0, **kw)
                dt = time.perf_counter() - t0
                f = fits.forces[0] * unit
                recs[k].setdefault(ground, {})[name] = {
                    "fn": f[:, 0].tolist(), "ft": f[:, 1].tolist(), "seconds": dt}
                if name == "ours":
                    t0 = time.perf_counter()
                    fn, ft = _fit_from(img, z)
                    recs[k][ground]["ours_near"] = {"fn": fn.tolist(), "ft": ft.tolist(),
                                                    "seconds": time.perf_counter() - t0}
            # the same disks in one batched call: one patch canvas per case, side by side
            side = max(i.shape[0] for i in imgs)
            canvas = np.zeros((side, side * len(imgs)), np.float64)
            xs, ys, rs = [], [], []
            kmax = max(len(z["phi"]) for z in cases)
            ang = np.full((len(cases), kmax), np.nan)
            for k, (z, img) in enumerate(zip(cases, imgs)):
                canvas[:img.shape[0], k * side:k * side + img.shape[1]] = img
                xs.append(float(z["cx"]) + k * side)
                ys.append(float(z["cy"]))
                rs.append(float(z["r"]))
                ang[k, :len(z["phi"])] = z["phi"]
            t0 = time.perf_counter()
            fit_disks(canvas, xs, ys, rs, ang, np.zeros(ang.shape, bool), rng=0, **kw)
            batched[f"{ground}/{name}"] = (time.perf_counter() - t0) / len(cases)
    for p, rec in zip(files, recs):
        p.with_suffix(".ours.json").write_text(json.dumps(rec))
    out.joinpath("batched.json").write_text(json.dumps(batched))
    print(f"ours: {len(files)} cases fitted", flush=True)


# --------------------------------------------------------------------------- table
def _errors(z: dict, fit: dict) -> tuple[list[float], list[float]]:
    fn_t, ft_t = np.asarray(z["fn"], float), np.asarray(z["ft"], float)
    fn, ft = np.asarray(fit["fn"], float), np.asarray(fit["ft"], float)
    big = fn_t >= 0.1 * float(z["mean_fn"])
    rel = np.abs(fn - fn_t)[big] / fn_t[big]
    tan = np.abs(ft - ft_t)[big] / fn_t[big]
    return rel.tolist(), tan.tolist()


def _table(out: Path) -> dict:
    files = sorted(out.glob("case*.npz"))
    batched = json.loads(out.joinpath("batched.json").read_text())
    rows = {}
    tools = (("pepe, start +-40 %", "pepe", "near"), ("pepe, its G^2 start", "pepe", "g2"),
             ("pepe, start 0.1 N", "pepe", "flat"),
             ("ours, blind start", "ours", "ours"), ("ours blur=0, blind", "ours", "ours_blur0"),
             ("ours, start +-40 %", "ours", "ours_near"))
    for ground in GROUNDS:
        for label, tool, variant in tools:
            times, rel, tan, failed, per_case = [], [], [], 0, []
            for p in files:
                z = dict(np.load(p))
                src = json.loads(p.with_suffix(f".{tool}.json").read_text()).get(ground, {})
                fit = src.get(variant)
                if fit is None:
                    continue
                if "error" in fit:
                    failed += 1
                    per_case.append({"case": p.stem, "error": fit["error"]})
                    continue
                e_rel, e_tan = _errors(z, fit)
                times.append(fit["seconds"])
                rel += e_rel
                tan += e_tan
                per_case.append({"case": p.stem, "seconds": fit["seconds"],
                                 "fn_rel_median": float(np.median(e_rel)) if e_rel else None})
            if not times and not failed:
                continue
            key = f"{ground}/{label}"
            rows[key] = {
                "ground": ground, "tool": label, "disks": len(times), "failed": failed,
                "contacts": len(rel),
                "s_median": float(np.median(times)) if times else np.nan,
                "s_max": float(np.max(times)) if times else np.nan,
                "fn_rel_median": float(np.median(rel)) if rel else np.nan,
                "fn_rel_p90": float(np.percentile(rel, 90)) if rel else np.nan,
                "ft_err_median": float(np.median(tan)) if tan else np.nan,
                "batched_s_per_disk": batched.get(f"{ground}/{variant}"),
                "cases": per_case}
    return rows


def _print(rows: dict, files: list[Path]) -> None:
    z = [dict(np.load(p)) for p in files]
    radii = sorted({float(c["r"]) for c in z})
    nk = [len(c["phi"]) for c in z]
    print(f"\n{len(files)} disks (radii {radii} px, {min(nk)}-{max(nk)} force points each) from "
          f"{sorted({str(c['scene_desc']) for c in z})}")
    print("ground 'ours': our renderer (capped Flamant, 1 px blur, 5 % noise, 8 bit); ground "
          "'pepe': pepe's genSyntheticResponse + 5 % noise")
    head = (f"{'ground':6s} {'tool':24s} {'disks':>5s} {'fail':>4s} {'contacts':>8s} "
            f"{'median s/disk':>13s} {'max s/disk':>10s} {'fn err med':>10s} {'fn err p90':>10s} "
            f"{'ft err/fn med':>13s}  batched s/disk")
    print(head)
    print("-" * len(head))
    for r in rows.values():
        b = r["batched_s_per_disk"]
        print(f"{r['ground']:6s} {r['tool']:24s} {r['disks']:5d} {r['failed']:4d} "
              f"{r['contacts']:8d} {r['s_median']:13.3f} {r['s_max']:10.3f} "
              f"{r['fn_rel_median']:10.3f} {r['fn_rel_p90']:10.3f} {r['ft_err_median']:13.3f}  "
              + (f"{b:.3f}" if b is not None else "-"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pepe-python", default="/work/pepe-env/bin/python",
                    help="interpreter of the benchmark-only venv with pepe-granular")
    ap.add_argument("--our-python", default=sys.executable,
                    help="interpreter of the project's venv (default: this one)")
    ap.add_argument("--cases", type=int, default=12, help="disks")
    ap.add_argument("--n", type=int, default=80, help="disks per mechanical scene")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--radii", default="20,28", help="disk radii of the scenes, px")
    ap.add_argument("--px-per-m", type=float, default=10000.0, help="image scale of the scenes")
    ap.add_argument("--pepe-maxevals", type=int, default=300)
    ap.add_argument("--pepe-method", default="nelder")
    ap.add_argument("--pepe-starts", default="near,g2,flat",
                    help="pepe's starts: near (within 40 %% of the truth), g2 (its own G^2 "
                    "guess), flat (0.1 N, alpha 0)")
    ap.add_argument("--out", type=Path, default=None, help="case folder (default: a new one "
                    "under /tmp)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--worker", choices=("make", "pepe", "ours"), default=None,
                    help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker == "make":
        _make(a.out, a.cases, a.seed, a.n, tuple(float(v) for v in a.radii.split(",")),
              a.px_per_m)
        return 0
    if a.worker == "pepe":
        _pepe(a.out, a.pepe_maxevals, a.pepe_method, tuple(a.pepe_starts.split(",")))
        return 0
    if a.worker == "ours":
        _ours(a.out)
        return 0
    out = a.out or Path(f"/tmp/bench_forces_pepe_{os.getpid()}")
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, **THREADS}
    print(f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {platform.platform()}, "
          f"{os.cpu_count()} cpus; cases in {out}", flush=True)
    steps = [(a.our_python, "make", ["--cases", str(a.cases), "--n", str(a.n), "--seed",
                                     str(a.seed), "--radii", a.radii, "--px-per-m",
                                     str(a.px_per_m)]),
             (a.pepe_python, "pepe", ["--pepe-maxevals", str(a.pepe_maxevals), "--pepe-method",
                                      a.pepe_method, "--pepe-starts", a.pepe_starts]),
             (a.our_python, "ours", [])]
    for exe, worker, extra in steps:
        cmd = [exe, str(HERE), "--worker", worker, "--out", str(out), *extra]
        if subprocess.run(cmd, env=env).returncode:
            print(f"step {worker} failed: {' '.join(cmd)}")
            return 1
    files = sorted(out.glob("case*.npz"))
    rows = _table(out)
    _print(rows, files)
    pv = json.loads(files[0].with_suffix(".pepe.json").read_text()).get("pepe_version")
    print(f"pepe-granular {pv}; pepe: Nelder-Mead ({a.pepe_method}, {a.pepe_maxevals} evals), "
          "starts: near = within 40 % of the true forces, G^2 = its initialForceSolve guess, "
          "0.1 N = its own test's start (alpha 0); ours: blind start")
    if a.json:
        a.json.write_text(json.dumps({"rows": rows, "pepe_version": pv}, indent=1,
                                     default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
