"""Disk and loaded-contact figures of the pipeline against the real-frame truth tables.

    .venv/bin/python scripts/bench_real.py [--real /work/shared/data/real] [--case pegs-tif ...]

Runs the example configs (docs/examples/<set>.toml) on each tabled frame and prints disk recall and
precision (match within half a radius, disks >= 50 % visible), centre error, and loaded-contact
recall and precision where contacts are tabled (scripts/real_truth/score.py, docs/real_truth.md).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "real_truth"))
import score  # noqa: E402

DEFAULT_REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, default=DEFAULT_REAL)
    ap.add_argument("--case", action="append", choices=[c[0] for c in score.CASES])
    a = ap.parse_args(argv)
    if not a.real.is_dir():
        print(f"real frames not found at {a.real}")
        return 1
    cases = [c for c in score.CASES if a.case is None or c[0] in a.case]
    print(f"{'case':16s} {'truth':>5s} {'det':>4s} {'recall':>7s} {'prec':>6s} "
          f"{'ctr_med':>7s} {'ctr_p95':>7s} {'ctr_max':>7s} {'dr_med':>6s} {'c_rec':>6s} "
          f"{'c_prec':>6s} {'c_tp/fp':>7s}")
    for case in cases:
        with tempfile.TemporaryDirectory() as tmp:
            r = score.score_case(a.real, case, Path(tmp))
        crec = f"{r['contact_recall']:.3f}" if "contact_recall" in r else "-"
        cprec = f"{r['contact_precision']:.3f}" if "contact_precision" in r else "-"
        ctp = f"{r['contact_tp']}/{r['contact_fp']}" if "contact_tp" in r else "-"
        print(f"{r['case']:16s} {r['truth']:5d} {r['detected']:4d} {r['recall']:7.3f} "
              f"{r['precision']:6.3f} {r['centre_err_median']:7.2f} {r['centre_err_p95']:7.2f} "
              f"{r['centre_err_max']:7.2f} {r['radius_bias_median']:6.2f} {crec:>6s} {cprec:>6s} "
              f"{ctp:>7s}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
