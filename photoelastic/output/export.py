"""A finished run's disks and contacts in the conventions PeGS users read.

PeGS and PeGS2 (MATLAB) number from 1 and mark a particle's wall with ``edge``: -1 / 1 the
left / right wall, -2 / 2 the top / bottom one, 0 none; their particle finder writes
``<frame>_centers.txt`` as ``x,y,r,edge`` rows without a header (pegs-step09's PeGS2 file). Our
tables are 0-based with the origin at the centre of the top-left pixel, which is MATLAB's
(1, 1), and our wall ids are -1 left, -2 right, -3 top, -4 bottom (``schema``). This module
converts: per frame ``<frame>_centers.txt`` (x + 1, y + 1, r, edge),
``<frame>_contacts.txt`` (a header line, then ``i,j,edge,x,y,beta,alpha,f,gap`` of the valid
contacts: i and j the 1-based rows of the centers file, j = 0 and edge the wall's PeGS code for
a wall contact (edge 0 for a disk pair: codes 1 and 2 would read as rows); x, y 1-based,
px; beta the contact's angle from i's centre and alpha the force's angle from the normal, PeGS2's
``betas`` and ``alphas``, radians in image axes (y down); f the force magnitude, NaN where no
force was fitted) and ``<frame>_walls.txt`` (``edge,x0,y0,nx,ny``: a point on each wall's inner
face, 1-based px, and its inward normal).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from photoelastic import schema

#: our wall ids -> PeGS edge codes
PEGS_EDGE = {-1: -1, -2: 1, -3: -2, -4: 2}


def pegs_tables(disks: pd.DataFrame, contacts: pd.DataFrame | None,
                forces: pd.DataFrame | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(centers, contacts) of one frame in PeGS conventions (module docstring).

    Parameters
    ----------
    disks : the frame's disks table (id, x, y, r; px, 0-based).
    contacts : its contacts table (i, j, x, y, gap, valid), or None.
    forces : its forces table (i, j, fn, ft), or None: alpha and f where given.

    Returns
    -------
    centers : DataFrame x, y, r, edge (a row per disk, in the order of ``disks``; x, y
        1-based; edge the PeGS code of the wall of its valid wall contact with the smallest
        gap, 0 without one).
    contacts : DataFrame i, j, edge, x, y, beta, alpha, f, gap (valid contacts; i, j 1-based
        rows of ``centers``, a wall: j 0 and its edge code; module docstring).
    """
    ids = disks[schema.ID].to_numpy(dtype=int)
    row = {int(d): k + 1 for k, d in enumerate(ids)}
    edge = np.zeros(len(disks), int)
    out_c = pd.DataFrame({k: pd.Series(dtype=int if k in ("i", "j", "edge") else float)
                          for k in ("i", "j", "edge", "x", "y", "beta", "alpha", "f", "gap")})
    if contacts is not None and len(contacts):
        c = contacts
        if schema.VALID in c:
            c = c[c[schema.VALID].astype(bool)]
        c = c[c[schema.I].isin(row.keys()) & (c[schema.J].isin(row.keys())
                                              | c[schema.J].isin(PEGS_EDGE.keys()))]
        walls = c[c[schema.J] < 0].sort_values(schema.GAP, ascending=False)
        for i, j in zip(walls[schema.I].to_numpy(int), walls[schema.J].to_numpy(int)):
            edge[row[int(i)] - 1] = PEGS_EDGE[int(j)]   # the smallest gap is written last
        jj = c[schema.J].to_numpy(int)
        ii = c[schema.I].to_numpy(int)
        pos = disks.set_index(schema.ID)
        cx, cy = c[schema.X].to_numpy(float), c[schema.Y].to_numpy(float)
        beta = np.arctan2(cy - pos.loc[ii, schema.Y].to_numpy(float),
                          cx - pos.loc[ii, schema.X].to_numpy(float))
        fn = np.full(len(c), np.nan)
        ft = np.full(len(c), np.nan)
        if forces is not None and len(forces):
            fmap = {(int(a), int(b)): (n, t) for a, b, n, t in zip(
                forces[schema.I], forces[schema.J], forces[schema.FN], forces[schema.FT])}
            for k, key in enumerate(zip(ii.tolist(), jj.tolist())):
                fn[k], ft[k] = fmap.get(key, (np.nan, np.nan))
        out_c = pd.DataFrame({
            "i": [row[int(i)] for i in ii],
            "j": [0 if j < 0 else row[int(j)] for j in jj],
            "edge": [PEGS_EDGE[int(j)] if j < 0 else 0 for j in jj],
            "x": cx + 1.0, "y": cy + 1.0, "beta": beta, "alpha": np.arctan2(ft, fn),
            "f": np.hypot(fn, ft), "gap": c[schema.GAP].to_numpy(float)})
    centers = pd.DataFrame({"x": disks[schema.X].to_numpy(float) + 1.0,
                            "y": disks[schema.Y].to_numpy(float) + 1.0,
                            "r": disks[schema.R].to_numpy(float), "edge": edge})
    return centers, out_c


def export_pegs(out: str | Path, dest: str | Path | None = None) -> list[Path]:
    """Write every frame of the run in ``out`` as PeGS-style text files into ``dest``
    (default ``out/pegs``); returns the files written. Only frames that resolve inside
    ``out`` are read (:func:`photoelastic.output.results.read_results`)."""
    from photoelastic.output.results import read_results

    out = Path(out)
    dest = Path(dest) if dest is not None else out / "pegs"
    res = read_results(out, tables=("disks", "contacts", "forces"))
    dest.mkdir(parents=True, exist_ok=True)
    written = []
    for name, disks in res.disks.groupby("frame", sort=False):
        cont = res.contacts[res.contacts["frame"] == name] if len(res.contacts) else None
        frc = res.forces[res.forces["frame"] == name] if len(res.forces) else None
        centers, pairs = pegs_tables(disks, cont, frc)
        tables = [("centers", centers, False), ("contacts", pairs, True),
                  ("walls", _walls(out / str(name)), True)]
        for suffix, table, header in tables:
            path = dest / f"{name}_{suffix}.txt"
            tmp = path.with_name(path.name + ".part")
            table.to_csv(tmp, header=header, index=False, float_format="%.6f")
            tmp.replace(path)
            written.append(path)
    return written


def _walls(folder: Path) -> pd.DataFrame:
    """The frame's walls (frame.json "walls") as edge, x0, y0 (1-based), nx, ny."""
    import json
    try:
        walls = json.loads((folder / schema.FRAME_FILE).read_text(encoding="utf-8")).get("walls")
    except (OSError, ValueError, AttributeError):
        walls = None
    rows = [{"edge": PEGS_EDGE.get(int(w["id"]), 0), "x0": float(w["x0"]) + 1.0,
             "y0": float(w["y0"]) + 1.0, "nx": float(w["nx"]), "ny": float(w["ny"])}
            for w in (walls if isinstance(walls, list) else []) if isinstance(w, dict)]
    return pd.DataFrame(rows, columns=["edge", "x0", "y0", "nx", "ny"])
