"""Command line: ``python -m synthetic_images -o OUT [--kind jammed --n 200 ...]``;
``--realism NAME`` writes a rung of the realism ladder (:mod:`synthetic_images.realism`)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from synthetic_images.packings import CHAIN_FORCE
from synthetic_images.realism import RUNGS, rung_scene
from synthetic_images.render import LAYOUTS, POLARITIES, RenderOptions
from synthetic_images.scenes import KINDS, demo, make_scene, write_scene, write_series

log = logging.getLogger("synthetic_images")


def build_parser(prog: str = "python -m synthetic_images") -> argparse.ArgumentParser:
    """The command line parser; ``prog`` is the command name its usage shows."""
    ap = argparse.ArgumentParser(
        prog=prog,
        description="Write synthetic photoelastic scenes with ground truth.")
    ap.add_argument("-o", "--out", required=True, type=Path, help="output folder")
    ap.add_argument("--kind", choices=KINDS, default="jammed")
    ap.add_argument("--n", type=int, default=200, help="disks (jammed, planted)")
    ap.add_argument("--radii", type=float, nargs="+", default=[20.0, 28.0], help="radii, px")
    ap.add_argument("--polydispersity", type=float, default=0.0)
    ap.add_argument("--aspect", type=float, default=1.0, help="box width / height")
    ap.add_argument("--nx", type=int, default=10, help="lattice disks per row")
    ap.add_argument("--ny", type=int, default=10, help="lattice rows")
    ap.add_argument("--disorder", type=float, default=0.0, help="lattice noise, radii")
    ap.add_argument("--load", type=float, default=None,
                    help="downward point load (N) on the top-centre disk (jammed)")
    ap.add_argument("--chain-force", type=float, default=CHAIN_FORCE,
                    help=f"planted chain force, N (default {CHAIN_FORCE}: the linear G^2 range of "
                         "the default render)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--layout", choices=LAYOUTS, default="channels")
    ap.add_argument("--polarity", choices=POLARITIES, default="dark")
    ap.add_argument("--noise", type=float, default=0.02)
    ap.add_argument("--blur", type=float, default=1.0, help="PSF sigma, px")
    ap.add_argument("--f-sigma", type=float, default=100.0, help="N/m")
    ap.add_argument("--bit-depth", type=int, choices=(8, 16), default=8)
    ap.add_argument("--frames", type=int, default=1, help=">1 writes a time series")
    ap.add_argument("--drift", type=float, default=0.3, help="series step, px")
    ap.add_argument("--demo", action="store_true",
                    help="write the bundled demo scene (a short loaded time series) and exit")
    ap.add_argument("--realism", choices=list(RUNGS), default=None,
                    help="a jammed scene on this rung of the realism ladder (--n, --radii, "
                         "--seed, --load, --noise apply; the rung sets the rest)")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def main(argv: list[str] | None = None, *, prog: str = "python -m synthetic_images") -> int:
    """Entry point; returns the exit status (0 on success, 2 on a bad option). ``prog``:
    the command name usage messages give (``photoelastic synth`` from the package CLI)."""
    args = build_parser(prog).parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if args.demo:
        out = demo(args.out)
        print(f"demo scene: {out}")
        return 0
    if args.realism is not None:
        loads = None if args.load is None else [{"disk": "top-centre", "fx": 0.0,
                                                 "fy": float(args.load)}]
        try:
            out = write_scene(rung_scene(args.realism, n=args.n, seed=args.seed, loads=loads,
                                         radii=tuple(args.radii),
                                         base={"noise": args.noise}), args.out)
        except ValueError as exc:
            print(f"synthetic_images: {exc}", file=sys.stderr)
            return 2
        log.info("wrote %s", out)
        return 0
    opts = RenderOptions(layout=args.layout, polarity=args.polarity, noise=args.noise,
                         blur_sigma=args.blur, f_sigma=args.f_sigma, bit_depth=args.bit_depth)
    kw: dict = {"render": opts, "rng": args.seed}
    if args.kind in ("jammed", "planted"):
        kw.update(n=args.n, radii=tuple(args.radii), polydispersity=args.polydispersity,
                  aspect=args.aspect)
        if args.kind == "planted":
            kw["chain_force"] = args.chain_force
    else:
        kw.update(nx=args.nx, ny=args.ny, r=float(args.radii[0]), disorder=args.disorder)
    if args.load is not None:
        # make_scene rejects loads where they do not apply (lattices, planted)
        kw["loads"] = [{"disk": "top-centre", "fx": 0.0, "fy": float(args.load)}]
    try:
        if args.frames > 1:
            out = write_series(args.out, frames=args.frames, drift=args.drift,
                               kind=args.kind, **kw)
        else:
            out = write_scene(make_scene(args.kind, **kw), args.out)
    except ValueError as exc:
        print(f"synthetic_images: {exc}", file=sys.stderr)
        return 2
    log.info("wrote %s", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
