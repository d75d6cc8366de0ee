"""Command line: ``photoelastic run | synth | report | config | radius``.

The CLI owns the console (logging set-up, progress bars); the library only logs.
Exit codes: 0 success, 1 at least one frame failed, 2 usage or configuration error.
Each subcommand imports its machinery when it runs, so ``photoelastic --help`` starts at once.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import signal
import sys
import time
from pathlib import Path

from photoelastic import __version__

log = logging.getLogger("photoelastic")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="photoelastic", description=(
        "Photoelastic granular images -> disks, contacts, fabric tensors, predicted and observed "
        "force chains, scores and a report."))
    p.add_argument("--version", action="version", version=f"photoelastic {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run the pipeline on frames (files, folders, globs)")
    r.add_argument("inputs", nargs="+", metavar="INPUT", help="image files, folders or globs")
    r.add_argument("-o", "--out", required=True, help="output folder")
    r.add_argument("--config", help="TOML config file (see `photoelastic config`)")
    r.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="set one config key over the file (repeatable; a TOML value or a word: "
                        "--set detect.radius_min=14 --set input.layout=channels)")
    r.add_argument("--jobs", type=int, help="worker processes (overrides run.jobs)")
    r.add_argument("--outputs", help="comma-separated outputs: all or disks,contacts,fabric,"
                   "curves,chains,forces,score,overlay (overrides output.outputs)")
    r.add_argument("--scheduler", help="dask.distributed scheduler address tcp://host:port, or "
                   "local:N for a local cluster of N workers (on 127.0.0.1: for machines "
                   "whose users you trust)")
    r.add_argument("--dashboard", action="store_true", help="with --scheduler local:N: start "
                   "the dask dashboard, on 127.0.0.1")
    r.add_argument("--force-jobs", action="store_true", help="allow more workers than cores")
    r.add_argument("--force", action="store_true", help="redo frames whose outputs are current")
    r.add_argument("--no-report", action="store_true", help="do not build report.html")
    r.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    r.add_argument("-v", "--verbose", action="store_true", help="debug logging")

    s = sub.add_parser("synth", help="write synthetic scene folders with ground truth",
                       add_help=False)
    s.add_argument("args", nargs=argparse.REMAINDER)

    rep = sub.add_parser("report", help="rebuild report.html from an output folder")
    rep.add_argument("out", help="output folder of a previous run")

    ex = sub.add_parser("export", help="write a finished run's disks and contacts in PeGS "
                        "conventions (1-based, PeGS edge codes)")
    ex.add_argument("out", help="output folder of a previous run")
    ex.add_argument("--pegs", action="store_true", help="PeGS2's layout (the one format "
                    "written: the flag says so)")
    ex.add_argument("--to", help="folder for the files (default OUT/pegs)")
    c = sub.add_parser("config", help="print the config reference, or check a config file")
    c.add_argument("--check", metavar="FILE", help="validate FILE and print the resolved config")
    c.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="with --check: set one key over FILE first (repeatable)")
    c.add_argument("--template", nargs="?", const="-", metavar="FILE",
                   help="write a commented TOML config with every key and its default to FILE "
                        "(or print it)")

    rad = sub.add_parser("radius", help="estimate the disk radius range of a frame")
    rad.add_argument("input", metavar="INPUT", help="an image file (or a folder: its first frame)")
    rad.add_argument("--config", help="TOML config file (input layout, channels, polarity)")
    cal = sub.add_parser("calibrate", help="fit photo.f_sigma to frames of one disk under "
                         "known diametric loads")
    cal.add_argument("inputs", nargs="+", metavar="INPUT", help="frames (files, folders, globs)")
    cal.add_argument("--loads", required=True, help="comma-separated loads in N, one per frame "
                     "in listing order")
    cal.add_argument("--config", help="TOML config file (input layout, px_per_mm, radius range)")
    cal.add_argument("--angle", type=float, default=90.0, help="load direction through the "
                     "disk, degrees from the x axis (90: vertical)")
    return p


def _cmd_calibrate(a: argparse.Namespace) -> int:
    from photoelastic.io.decode import FrameError
    from photoelastic.pipeline.calibrate import calibrate_frames
    from photoelastic.pipeline.config import ConfigError, load_config
    try:
        try:
            loads = [float(v) for v in a.loads.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"--loads: expected comma-separated numbers of N, got "
                             f"{a.loads!r}") from None
        cfg = load_config(a.config)
        cal, recs = calibrate_frames(a.inputs, loads, cfg, angle_deg=a.angle)
    except (ConfigError, FrameError, ValueError) as exc:
        _print_error(exc)
        return 2
    _print("   frame                     load N   fitted fringe-px   off the line")
    for r in recs:
        _print(f"  {r['frame'][:24]:24s} {r['load']:9.4g} {r['q']:14.4g} "
              f"{100 * r['residual']:+11.2f} %")
    _print(f"f_sigma = {cal.f_sigma:.5g} +- {cal.f_sigma_err:.2g} N/m ({len(recs)} frames)")
    _print("[photo]")
    _print(f"f_sigma = {cal.f_sigma:.5g}")
    return 0


#: control characters (C0 but tab and newline, DEL, C1): a file name holding an ANSI
#: escape must not drive the terminal
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def clean_text(text: object) -> str:
    """``text`` with every control character shown as a backslash escape (inert)."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", str(text))


def _print(*parts: object, file=None) -> None:
    print(*(clean_text(p) for p in parts), file=file)


class _CleanFilter(logging.Filter):
    """Console log lines with control characters made inert (frame names, errors)."""

    def filter(self, record: logging.LogRecord) -> bool:
        """Render the message once, cleaned."""
        msg = record.getMessage()
        if _CONTROL.search(msg):
            record.msg, record.args = clean_text(msg), None
        return True


def _print_error(exc: BaseException) -> None:
    """One "photoelastic: error:" line per problem (a config file can have several)."""
    for line in str(exc).splitlines() or [type(exc).__name__]:
        _print(f"photoelastic: error: {line}", file=sys.stderr)


def _setup_logging(quiet: bool = False, verbose: bool = False) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose else logging.INFO)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    from photoelastic.pipeline.frame import FrameNameFilter
    for h in logging.getLogger().handlers:    # "[frame] message" while a frame runs
        if not any(isinstance(f, FrameNameFilter) for f in h.filters):
            h.addFilter(FrameNameFilter())
        if not any(isinstance(f, _CleanFilter) for f in h.filters):
            h.addFilter(_CleanFilter())
    if not verbose:   # dask's cluster start-up chatter (~30 INFO lines) is not the run's
        logging.getLogger("distributed").setLevel(max(level, logging.WARNING))


class _Progress:
    """A bar on a terminal; periodic log lines otherwise."""

    def __init__(self, enabled: bool = True) -> None:
        self.bar = None
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.last = 0.0

    def __call__(self, done: int, total: int, row: dict) -> None:
        if not self.enabled:
            return
        if self.tty:
            if self.bar is None:
                from tqdm import tqdm
                self.bar = tqdm(total=total, initial=done, unit="frame", file=sys.stderr)
            else:
                self.bar.update(done - self.bar.n)
            return
        now = time.monotonic()
        if done == total or now - self.last >= 10.0:
            self.last = now
            log.info("%d/%d frames done", done, total)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _term_as_interrupt():
    """SIGTERM (a scheduler's cancel, ``kill``) stops a run as Ctrl-C does: the finished
    frames' records are written and the workers shut down. Returns the old handler (None
    off the main thread, where no handler can be set)."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:
        return None


def _cmd_run(a: argparse.Namespace) -> int:
    from photoelastic.io.decode import FrameError
    from photoelastic.pipeline.config import ConfigError, load_config
    from photoelastic.pipeline.lock import OutputLocked
    from photoelastic.pipeline.runner import run

    try:
        cfg = load_config(a.config, overrides=a.set)
        if a.jobs is not None:
            if a.jobs < 1:
                raise ConfigError(f"--jobs: {a.jobs} is below the minimum 1")
            cfg.run.jobs = a.jobs
        if a.outputs is not None:
            from photoelastic.pipeline.config import OUTPUT_NAMES
            outs = [o.strip() for o in a.outputs.split(",") if o.strip()]
            bad = [o for o in outs if o not in OUTPUT_NAMES]
            if bad or not outs:
                raise ConfigError(f"--outputs: unknown output {bad[0] if bad else ''!r} "
                                  f"(known: {', '.join(OUTPUT_NAMES)})")
            cfg.output.outputs = outs
    except ConfigError as exc:
        _print_error(exc)
        return 2
    prog = _Progress(enabled=not a.quiet)
    old_term = _term_as_interrupt()
    try:
        res = run(a.inputs, cfg, a.out, force=a.force, scheduler=a.scheduler, progress=prog,
                  command=sys.argv, write_report=not a.no_report, dashboard=a.dashboard,
                  force_jobs=a.force_jobs)
    except (FrameError, ConfigError, ValueError, OutputLocked) as exc:
        prog.close()
        _print_error(exc)
        return 2
    except OSError as exc:      # e.g. an output folder that cannot be written
        prog.close()
        where = f"{exc.filename}: " if exc.filename else ""
        _print(f"photoelastic: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        prog.close()
        _print(f"photoelastic: interrupted; the finished frames are recorded in {a.out} "
              f"(summary.csv, run.json): rerun the same command to resume", file=sys.stderr)
        return 130
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    prog.close()
    out = Path(a.out)
    n = len(res.rows)
    n_suspect = sum(r.get("status") == "suspect" for r in res.rows)
    also = f"{n_suspect} suspect, " if n_suspect else ""
    _print(f"{n} frame(s): {n - res.n_failed - n_suspect} ok, {also}{res.n_failed} failed, "
           f"{res.n_skipped} already current; {res.seconds:.2f} s")
    for r in res.rows:
        if r.get("status") == "failed":
            _print(f"  failed: {r.get('frame')}: {r.get('error')}")
        elif r.get("status") == "suspect":
            _print(f"  suspect: {r.get('frame')}: the decoder reported a damaged image "
                   f"(frame.json warnings)")
    _print(f"outputs: {out.resolve()}")
    if res.report is not None:
        _print(f"report:  {Path(res.report).resolve()}")
    elif not a.no_report:
        _print("report:  not built (the error is above)")
    return res.exit_code


def _cmd_synth(a: argparse.Namespace) -> int:
    from synthetic_images.__main__ import main as synth_main
    return synth_main(a.args, prog="photoelastic synth")


def _cmd_report(a: argparse.Namespace) -> int:
    from photoelastic.output.report import build_report
    out = Path(a.out)
    if not out.is_dir():
        _print(f"photoelastic: error: {out}: not an output folder", file=sys.stderr)
        return 2
    try:
        path = build_report(out)
    except OSError as exc:      # a read-only or full folder
        where = f"{exc.filename}: " if exc.filename else f"{out}: "
        _print(f"photoelastic: error: cannot write the report: {where}"
               f"{exc.strerror or exc}", file=sys.stderr)
        return 2
    except Exception as exc:    # a damaged output folder: one line, not a traceback
        _print(f"photoelastic: error: {out}: cannot build the report "
               f"({type(exc).__name__}: {' '.join(str(exc).split())})", file=sys.stderr)
        return 2
    _print(f"report: {path.resolve()}")
    return 0


def _cmd_export(a: argparse.Namespace) -> int:
    from photoelastic.output.export import export_pegs
    if not (Path(a.out) / "summary.csv").is_file():
        _print(f"photoelastic: error: {a.out}: not an output folder of a run (no summary.csv)",
               file=sys.stderr)
        return 2
    try:
        files = export_pegs(a.out, a.to)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        _print(f"photoelastic: error: export: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    _print(f"{len(files) // 3} frame(s) written as PeGS text files to "
           f"{Path(a.to) if a.to else Path(a.out) / 'pegs'}")
    return 0


def _cmd_config(a: argparse.Namespace) -> int:
    from photoelastic.pipeline.config import ConfigError, config_to_dict, load_config
    from photoelastic.pipeline.config_doc import reference, template
    if a.template is not None:
        if a.template == "-":
            _print(template())
            return 0
        dest = Path(a.template)
        if dest.exists():
            _print(f"photoelastic: error: --template: {dest} exists (not overwritten)",
                   file=sys.stderr)
            return 2
        try:
            dest.write_text(template() + "\n", encoding="utf-8")
        except OSError as exc:
            _print(f"photoelastic: error: --template: {dest}: {exc.strerror or exc}",
                   file=sys.stderr)
            return 2
        _print(f"wrote {dest}")
        return 0
    if a.set and not a.check:
        _print("photoelastic: error: config --set needs --check FILE", file=sys.stderr)
        return 2
    if a.check:
        from photoelastic.pipeline.runner import check_runnable
        try:
            cfg = load_config(a.check, overrides=a.set)
            check_runnable(cfg)     # what `run` would refuse, refused here too
        except ConfigError as exc:
            _print_error(exc)
            return 2
        from photoelastic.output.sinks import dumps_json
        _print(dumps_json(config_to_dict(cfg)))
        return 0
    _print(reference())
    return 0


def _cmd_radius(a: argparse.Namespace) -> int:
    from photoelastic.io.decode import FrameError
    from photoelastic.io.listing import list_frames
    from photoelastic.pipeline.config import ConfigError, load_config
    from photoelastic.pipeline.radius import estimate_radius
    try:
        cfg = load_config(a.config)
        refs = list_frames([a.input], layout=cfg.input.layout,
                           particle_token=cfg.input.particle_token,
                           fringe_token=cfg.input.fringe_token)
        est = estimate_radius(refs[0], cfg)
    except (ConfigError, FrameError, ValueError) as exc:
        _print_error(exc)
        return 2
    _print(f"{refs[0].name}: radius bands tried (score = quality-weighted share of the image "
          f"the band's disks cover)")
    _print("   band px      disks  counted  score")
    for b in est["bands"]:
        mark = " <- best" if est["band"] == (b["lo"], b["hi"]) else ""
        _print(f"  {b['lo']:6.1f}-{b['hi']:<6.1f} {b['found']:6d} {b['counted']:8d}  "
              f"{b['score']:.3f}{mark}")
    if est["radius_min"] is None:
        _print("no disks found: give detect.radius_min and radius_max by hand")
        return 1
    _print(f"estimate: {est['n']} disks, median radius {est['median']:.1f} px")
    _print("[detect]")
    _print(f"radius_min = {est['radius_min']:.1f}")
    _print(f"radius_max = {est['radius_max']:.1f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The ``photoelastic`` command; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    if argv and argv[0] == "synth":  # forward everything, --help included, to the generator
        a = argparse.Namespace(command="synth", args=argv[1:])
    else:
        a = parser.parse_args(argv)
    _setup_logging(getattr(a, "quiet", False), getattr(a, "verbose", False))
    handlers = {"run": _cmd_run, "synth": _cmd_synth, "report": _cmd_report,
                "config": _cmd_config, "export": _cmd_export, "radius": _cmd_radius,
                "calibrate": _cmd_calibrate}
    try:
        return handlers[a.command](a)
    except BrokenPipeError:
        # the reader left (`photoelastic config | head`): not an error of ours; point stdout
        # at devnull so the interpreter's final flush does not raise again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
