"""Checks of a frame's contacts against its photoelastic signal (warnings a user can act on)."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from photoelastic import schema

log = logging.getLogger(__name__)

#: a disk in the top (1 - LOADED_QUANTILE) of the frame's disk G^2 carries force: it has at
#: least two valid contacts (one force cannot balance)
LOADED_QUANTILE = 0.75
#: ... when its G^2 is also at least this many times the frame's median disk G^2: on an
#: unloaded frame (a reference, frame 0 of a loading series) the top quartile is noise
LOADED_OVER_MEDIAN = 3.0


def loaded_without_contacts(disks: pd.DataFrame, contacts: pd.DataFrame | None) -> np.ndarray:
    """Ids of loaded disks with fewer than two valid contacts.

    Parameters
    ----------
    disks : DataFrame with columns id, g2 (and border, when known): the photo stage's table.
    contacts : contacts DataFrame (i, j, valid) or None; wall contacts count.

    Returns
    -------
    (K,) int array of disk ids: disks in the frame's top G^2 quartile, not cut by the
    image border, at least ``LOADED_OVER_MEDIAN`` times the median disk G^2 (an unloaded
    frame has no loaded disks), with fewer than two valid contacts. A disk lit by its
    fringes carries force, and a force needs at least two contacts to balance: such a
    disk is a contact the frame missed (or a radius the detector got wrong), not a
    rattler.
    """
    if schema.G2 not in disks.columns or len(disks) < 4:
        return np.zeros(0, np.int64)
    g = disks[schema.G2].to_numpy(dtype=float)
    fin = np.isfinite(g)
    if fin.sum() < 4:
        return np.zeros(0, np.int64)
    top = fin & (g >= np.quantile(g[fin], LOADED_QUANTILE)) & (g > 0)
    top &= g >= LOADED_OVER_MEDIAN * float(np.median(g[fin]))
    if schema.BORDER in disks.columns:
        top &= ~disks[schema.BORDER].to_numpy(dtype=bool)
    ids = disks[schema.ID].to_numpy(dtype=np.int64)
    deg = pd.Series(0, index=ids)
    if contacts is not None and len(contacts):
        c = contacts
        if schema.VALID in c.columns:
            c = c[c[schema.VALID].to_numpy(dtype=bool)]
        ends = np.concatenate([c[schema.I].to_numpy(np.int64), c[schema.J].to_numpy(np.int64)])
        counts = pd.Series(ends[ends >= 0]).value_counts()
        deg = deg.add(counts.reindex(ids, fill_value=0), fill_value=0)
    few = deg.to_numpy() < 2
    return ids[top & few]


def warn_loaded_without_contacts(disks: pd.DataFrame, contacts: pd.DataFrame | None) -> np.ndarray:
    """:func:`loaded_without_contacts`, logged as one warning when any (returns the ids)."""
    bad = loaded_without_contacts(disks, contacts)
    if len(bad):
        n_top = int(np.ceil((1 - LOADED_QUANTILE) * np.isfinite(
            disks[schema.G2].to_numpy(dtype=float)).sum()))
        log.warning("%d of the ~%d most loaded disks (top G^2 quartile) have fewer than two "
                    "valid contacts (ids %s%s): contacts are missing there (check the radii "
                    "and contacts on the overlay; docs/contacts.md)", len(bad), n_top,
                    ", ".join(str(i) for i in bad[:8]), ", ..." if len(bad) > 8 else "")
    return bad
