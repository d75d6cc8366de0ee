"""A finished run's disks and contacts in the conventions PeGS users read.

PeGS and PeGS2 (MATLAB) number from 1 and mark a particle's wall with ``edge``: -1 / 1 the
left / right wall, -2 / 2 the top / bottom one, 0 none; their particle finder writes
``<frame>_centers.txt`` as ``x,y,r,edge`` rows without a header (pegs-step09's PeGS2 file). Our
tables are 0-based with the origin at the centre of the top-left pixel, which is MATLAB's
(1, 1), and our wall ids are -1 left, -2 right, -3 top, -4 bottom (``schema``). This module
converts: per frame ``<frame>_centers.txt`` (x + 1, y + 1, r, edge) and
``<frame>_contacts.txt`` (``i,j,x,y,gap`` of the valid contacts, i and j the 1-based rows of the
centers file, a wall as its PeGS edge code in j; x, y 1-based, px).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from photoelastic import schema

#: our wall ids -> PeGS edge codes
PEGS_EDGE = {-1: -1, -2: 1, -3: -2, -4: 2}


def pegs_tables(disks: pd.DataFrame, contacts: pd.DataFrame | None
                ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(centers, contacts) of one frame in PeGS conventions (module docstring).

    Parameters
    ----------
    disks : the frame's disks table (id, x, y, r; px, 0-based).
    contacts : its contacts table (i, j, x, y, gap, valid), or None.

    Returns
    -------
    centers : DataFrame x, y, r, edge (a row per disk, in the order of ``disks``; x, y
        1-based; edge the PeGS code of the wall of its valid wall contact with the smallest
        gap, 0 without one).
    contacts : DataFrame i, j, x, y, gap (valid contacts; i, j 1-based rows of ``centers``,
        a wall as its edge code in j).
    """
    ids = disks[schema.ID].to_numpy(dtype=int)
    row = {int(d): k + 1 for k, d in enumerate(ids)}
    edge = np.zeros(len(disks), int)
    out_c = pd.DataFrame({"i": pd.Series(dtype=int), "j": pd.Series(dtype=int),
                          "x": pd.Series(dtype=float), "y": pd.Series(dtype=float),
                          "gap": pd.Series(dtype=float)})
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
        out_c = pd.DataFrame({
            "i": [row[int(i)] for i in c[schema.I].to_numpy(int)],
            "j": [PEGS_EDGE[int(j)] if j < 0 else row[int(j)] for j in jj],
            "x": c[schema.X].to_numpy(float) + 1.0, "y": c[schema.Y].to_numpy(float) + 1.0,
            "gap": c[schema.GAP].to_numpy(float)})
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
    res = read_results(out, tables=("disks", "contacts"))
    dest.mkdir(parents=True, exist_ok=True)
    written = []
    for name, disks in res.disks.groupby("frame", sort=False):
        cont = res.contacts[res.contacts["frame"] == name] if len(res.contacts) else None
        centers, pairs = pegs_tables(disks, cont)
        for suffix, table, header in (("centers", centers, False), ("contacts", pairs, True)):
            path = dest / f"{name}_{suffix}.txt"
            tmp = path.with_name(path.name + ".part")
            table.to_csv(tmp, header=header, index=False, float_format="%.6f")
            tmp.replace(path)
            written.append(path)
    return written
