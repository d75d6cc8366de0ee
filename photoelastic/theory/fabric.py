"""Blumenfeld fabric tensors per grain, and the two-phase (hyperbolic/elliptic) map.

For grain g and each loop l around it (a bounded face of the contact network),
``r^{lg}`` joins g's two contact points on l (in the walk order of the face) and
``R^{lg} = rho_l - rho_g`` joins the grain centre to the loop centre. Then

    C^g = sum_l r^{lg} (x) R^{lg},    P^g = sym(C^g),
    A^g = sum_l a^{lg},  a^{lg} = (r^{lg} x R^{lg}) / 2   (signed quadron areas),

with ``C_xy - C_yx = 2 A^g``. Loops are walked with positive orientation in the given
(image) coordinates, which makes the quadron areas of ordinary packings positive.
Reversing the orientation or mirroring the image maps P to -P (or its mirror image);
the characteristics do not depend on that choice.

Loop centre ``rho_l`` is the mean of the loop's contact points by default
(``loop_centre="vertex"``, Blumenfeld-Edwards), or the area centroid of the
contact-point polygon (``"centroid"``); the two differ for loops of four or more sides
and P depends on the choice.
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from photoelastic import schema as S
from photoelastic.theory.network import Network, build_network

log = logging.getLogger(__name__)

__all__ = ["corner_geometry", "grain_tensors", "fabric_tensors", "classify", "phase_map",
           "Z_ISOSTATIC"]

#: Mean coordination of an isostatic packing of rough (frictional) disks.
Z_ISOSTATIC = 3.0

LOOP_CENTRES = ("vertex", "centroid")


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def corner_geometry(network: Network, *, loop_centre: str = "vertex",
                    grain_xy: np.ndarray | None = None) -> dict:
    """Per-corner vectors: one corner per (grain, face) visit of the face walk.

    Parameters
    ----------
    network : Network
    loop_centre : {"vertex", "centroid"}
        Loop centre definition (see module docstring).
    grain_xy : (N, 2) array, optional
        Grain reference points rho_g (px); the disk centres by default. P of an interior
        grain does not depend on them (the r^{lg} close around the grain).

    Returns
    -------
    dict of arrays, K corners at grains (walls excluded):
        ``grain`` (K,) row index into the disks, ``face`` (K,), ``bounded`` (K,) bool,
        ``r`` (K, 2) px, ``R`` (K, 2) px, ``a`` (K,) signed quadron area px^2.
    """
    if loop_centre not in LOOP_CENTRES:
        raise ValueError(f"loop_centre must be one of {LOOP_CENTRES}, got {loop_centre!r}")
    net = network
    n = net.n_grains
    h = np.flatnonzero(net.he_dst < n)
    g = net.he_dst[h]
    face = net.he_face[h]
    centre = net.face_mean if loop_centre == "vertex" else net.face_centroid
    ref = net.xy if grain_xy is None else np.asarray(grain_xy, float)
    if ref.shape != net.xy.shape:
        raise ValueError(f"grain_xy must have shape {net.xy.shape}, got {ref.shape}")
    r = net.he_point[net.he_next[h]] - net.he_point[h]
    R = centre[face] - ref[g]
    return {"grain": g, "face": face, "bounded": net.face_bounded[face], "r": r, "R": R,
            "a": 0.5 * _cross(r, R)}


def grain_tensors(network: Network, *, loop_centre: str = "vertex",
                  include_exterior: bool = False, grain_xy: np.ndarray | None = None) -> dict:
    """Sum the corner contributions per grain.

    Parameters
    ----------
    include_exterior : bool
        Also count the corners on unbounded faces (each unbounded face as one loop,
        centred at its vertex mean or centroid). Used for the closure identities.

    Returns
    -------
    dict: ``C`` (N, 2, 2) px^2, ``P`` (N, 2, 2) px^2, ``area`` (N,) signed quadron area
    px^2, ``area_abs`` (N,) unsigned quadron area px^2, ``nloops`` (N,) int.
    """
    cg = corner_geometry(network, loop_centre=loop_centre, grain_xy=grain_xy)
    use = np.ones(len(cg["grain"]), bool) if include_exterior else cg["bounded"]
    g, r, R = cg["grain"][use], cg["r"][use], cg["R"][use]
    n = network.n_grains
    C = np.empty((n, 2, 2))
    for a in range(2):
        for b in range(2):
            C[:, a, b] = np.bincount(g, r[:, a] * R[:, b], minlength=n)
    P = 0.5 * (C + np.swapaxes(C, 1, 2))
    return {"C": C, "P": P, "area": np.bincount(g, cg["a"][use], minlength=n).astype(float),
            "area_abs": np.bincount(g, np.abs(cg["a"][use]), minlength=n).astype(float),
            "nloops": np.bincount(g, minlength=n)}


def scaled_det(pxx, pxy, pyy) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """P scaled by a power of two to a largest component in [0.5, 1), and its det.

    Only ratios decide the regime and the characteristics. The power-of-two scaling is
    exact, so the sign of det is that of the unscaled det wherever that one neither
    overflows nor underflows; where the scaled det is tiny enough to have underflowed
    (components ~1e150 apart) it is redone in extended precision (float80 where the
    platform has it). Returns scaled ``pxx, pxy, pyy`` (float) and ``det``.
    """
    raw = np.broadcast_arrays(*(np.asarray(v, float) for v in (pxx, pxy, pyy)))
    big = np.maximum(np.maximum(np.abs(raw[0]), np.abs(raw[1])), np.abs(raw[2]))
    expo = np.frexp(np.where((big > 0) & np.isfinite(big), big, 1.0))[1]
    pxx, pxy, pyy = (np.ldexp(v, -expo) for v in raw)
    det = pxx * pyy - pxy**2
    tiny = np.abs(det) < 1e-280
    if np.any(tiny):
        # From the unscaled values: a component ~1e-300 of the largest would already
        # have underflowed in the scaling.
        a, b, c = (np.asarray(v, np.longdouble) for v in raw)
        det = np.where(tiny, np.ldexp(a * c - b * b, -2 * expo), det)
    return pxx, pxy, pyy, det


def classify(pxx, pxy, pyy, scale, *, degenerate_tol: float = 1e-3) -> np.ndarray:
    """Regime of each tensor: hyperbolic (det P < 0), elliptic (det P >= 0), degenerate.

    ``degenerate`` when the Frobenius norm of P is below ``degenerate_tol * scale``, with
    ``scale`` the grain's unsigned quadron area (px^2): scale-free, and a perfect
    lattice (P = 0 up to round-off) is degenerate for any tolerance above ~1e-12.
    """
    pxx, pxy, pyy, scale = np.broadcast_arrays(
        *(np.asarray(v, float) for v in (pxx, pxy, pyy, scale)))
    # Scale-free: the same det sign as characteristics.directions, and a norm that
    # neither overflows nor underflows.
    _, _, _, det = scaled_det(pxx, pxy, pyy)
    big = np.maximum(np.maximum(np.abs(pxx), np.abs(pxy)), np.abs(pyy))
    safe = np.where(big > 0, big, 1.0)
    with np.errstate(invalid="ignore"):  # inf / inf: NaN norm, never "degenerate"
        norm = big * np.sqrt((pxx / safe) ** 2 + 2 * (pxy / safe) ** 2 + (pyy / safe) ** 2)
    out = np.where(det < 0, S.HYPERBOLIC, S.ELLIPTIC).astype(object)
    out[norm <= degenerate_tol * scale] = S.DEGENERATE
    return out


def fabric_tensors(disks: pd.DataFrame, contacts: pd.DataFrame, *, walls=None,
                   loop_centre: str = "vertex", degenerate_tol: float = 1e-3,
                   network: Network | None = None) -> pd.DataFrame:
    """Fabric tensor P^g, quadron area and regime of every disk.

    Parameters
    ----------
    disks : DataFrame with ``id, x, y, r`` (px).
    contacts : DataFrame with ``i, j, x, y, kind`` (wall rows j < 0).
    walls : list of Wall, optional
        Close boundary loops with these walls (inferred from wall rows when None).
    loop_centre : {"vertex", "centroid"}
    degenerate_tol : float
        Relative tolerance of :func:`classify`.
    network : Network, optional
        A network already built from the same tables (skips :func:`build_network`).

    Returns
    -------
    DataFrame, one row per disk in input order: ``id, pxx, pxy, pyy`` (px^2),
    ``area`` (signed quadron area A^g, px^2), ``regime`` (one of ``schema.REGIMES``),
    ``det`` (det P, px^4), ``nloops`` (bounded loops around the grain). Rattlers and
    dangling grains have NaN P and regime ``rattler``; boundary grains keep their
    incomplete P with regime ``boundary``.
    """
    if not 0 <= degenerate_tol < 1:
        raise ValueError(f"degenerate_tol must be in [0, 1), got {degenerate_tol}")
    net = network if network is not None else build_network(disks, contacts, walls=walls)
    if len(net.ids) != len(disks):
        raise ValueError("network was built from a different disks table")
    gt = grain_tensors(net, loop_centre=loop_centre)
    P = gt["P"]
    pxx, pxy, pyy = P[:, 0, 0].copy(), P[:, 0, 1].copy(), P[:, 1, 1].copy()
    regime = classify(pxx, pxy, pyy, gt["area_abs"], degenerate_tol=degenerate_tol)
    regime[net.boundary] = S.BOUNDARY
    dead = ~net.active
    regime[dead] = S.RATTLER
    for v in (pxx, pxy, pyy):
        v[dead] = np.nan
    area = gt["area"].copy()
    area[dead] = np.nan
    out = pd.DataFrame({S.ID: net.ids, S.PXX: pxx, S.PXY: pxy, S.PYY: pyy, S.AREA: area,
                        S.REGIME: regime, S.DET: pxx * pyy - pxy**2,
                        S.NLOOPS: gt["nloops"].astype(np.int64)})
    return out


def _extent(xy: np.ndarray) -> float:
    """Largest centre-to-centre distance within a cluster (px)."""
    if len(xy) < 2:
        return 0.0
    if len(xy) > 64:
        from scipy.spatial import ConvexHull, QhullError
        try:
            xy = xy[ConvexHull(xy).vertices]
        except QhullError:  # collinear cluster: its extremes along the main axis suffice
            d = xy - xy.mean(axis=0)
            ax = np.linalg.svd(d, full_matrices=False)[2][0]
            s = d @ ax
            xy = xy[[np.argmin(s), np.argmax(s)]]
    from scipy.spatial.distance import pdist
    return float(pdist(xy).max())


def _first_of(key: np.ndarray) -> np.ndarray:
    """True at the first occurrence of each key (the rest are repeats)."""
    first = np.zeros(len(key), bool)
    _, idx = np.unique(key, return_index=True)
    first[idx] = True
    return first


def phase_map(fabric: pd.DataFrame, disks: pd.DataFrame, contacts: pd.DataFrame) -> dict:
    """Two-phase summary of one frame: elliptic clusters, hyperbolic fraction, coordination.

    Parameters
    ----------
    fabric : DataFrame from :func:`fabric_tensors` (same disk order as ``disks``).
    disks, contacts : the tables the fabric was computed from.

    Returns
    -------
    dict. Scalars: ``n_grains`` (all disks), ``n_network`` (non-rattlers), ``n_rattlers``,
    ``n_boundary``, ``n_classified`` (grains with a complete P), ``n_hyperbolic``,
    ``n_elliptic``, ``n_degenerate``, ``frac_hyperbolic``, ``frac_elliptic``,
    ``frac_degenerate`` (fractions of ``n_classified``; NaN when it is 0), ``z_mean``
    (mean contacts per non-rattler grain, walls included), ``z_isostatic`` (3, rough
    disks), ``dz`` (= z_mean - 3), ``n_elliptic_clusters``, ``elliptic_cluster_max`` and
    ``elliptic_cluster_mean`` (grains), ``elliptic_cluster_max_d`` (largest cluster
    extent in mean disk diameters: max centre distance / d + 1). Lists (not for
    summary.csv): ``elliptic_cluster_sizes`` (grains, descending) and
    ``elliptic_cluster_extents_d``.
    """
    if len(fabric) != len(disks):
        raise ValueError("fabric and disks tables differ in length")
    ids = disks[S.ID].to_numpy(dtype=np.int64)
    if not np.array_equal(fabric[S.ID].to_numpy(dtype=np.int64), ids):
        raise ValueError("fabric rows are not in the order of the disks table")
    xy = disks[[S.X, S.Y]].to_numpy(dtype=float)
    dmean = 2.0 * float(disks[S.R].mean()) if len(disks) else np.nan
    reg = fabric[S.REGIME].to_numpy()
    n = len(ids)
    live = reg != S.RATTLER
    counts = {k: int((reg == k).sum()) for k in S.REGIMES}
    ncls = counts[S.HYPERBOLIC] + counts[S.ELLIPTIC] + counts[S.DEGENERATE]

    def frac(k: str) -> float:
        return counts[k] / ncls if ncls else float("nan")

    # Coordination of non-rattlers: contacts between live grains, and live grains' walls.
    order = np.argsort(ids, kind="stable")

    def rows(v):
        v = np.asarray(v, dtype=np.int64)
        if len(ids) == 0:
            return np.full(len(v), -1)
        k = order[np.clip(np.searchsorted(ids, v, sorter=order), 0, len(ids) - 1)]
        return np.where((ids[k] == v) & (v >= 0), k, -1)

    ci = rows(contacts[S.I]) if len(contacts) else np.zeros(0, int)
    cj_raw = contacts[S.J].to_numpy(dtype=np.int64) if len(contacts) else np.zeros(0, np.int64)
    cj = rows(cj_raw)
    ok_i = (ci >= 0) & live[np.maximum(ci, 0)]
    dd = ok_i & (cj >= 0) & live[np.maximum(cj, 0)]
    wl = ok_i & (cj_raw < 0)
    # a pair (or a grain-wall contact) listed twice, or as (j, i), is one contact, as
    # build_network counts it
    key = np.where(dd, np.minimum(ci, cj) * (n + 1) + np.maximum(ci, cj), -1)
    dd &= _first_of(key)
    wkey = np.where(wl, ci * (1 << 20) - cj_raw, -1)
    wl &= _first_of(wkey)
    z = np.bincount(ci[dd], minlength=n) + np.bincount(cj[dd], minlength=n) \
        + np.bincount(ci[wl], minlength=n)
    z_mean = float(z[live].mean()) if live.any() else float("nan")

    ell = reg == S.ELLIPTIC
    sizes, extents = [], []
    if ell.any():
        e = dd & ell[np.maximum(ci, 0)] & ell[np.maximum(cj, 0)]
        adj = sparse.coo_matrix((np.ones(int(e.sum())), (ci[e], cj[e])), shape=(n, n))
        _, lab = connected_components(adj, directed=False)
        lab = lab[ell]
        sub = xy[ell]
        for c in np.unique(lab):
            m = lab == c
            sizes.append(int(m.sum()))
            extents.append(_extent(sub[m]) / dmean + 1.0)
        order = np.argsort(sizes)[::-1]
        sizes = [sizes[k] for k in order]
        extents = [float(extents[k]) for k in order]
    return {
        "n_grains": n, "n_network": int(live.sum()), "n_rattlers": counts[S.RATTLER],
        "n_boundary": counts[S.BOUNDARY], "n_classified": ncls,
        "n_hyperbolic": counts[S.HYPERBOLIC], "n_elliptic": counts[S.ELLIPTIC],
        "n_degenerate": counts[S.DEGENERATE], "frac_hyperbolic": frac(S.HYPERBOLIC),
        "frac_elliptic": frac(S.ELLIPTIC), "frac_degenerate": frac(S.DEGENERATE),
        "z_mean": z_mean, "z_isostatic": Z_ISOSTATIC, "dz": z_mean - Z_ISOSTATIC,
        "n_elliptic_clusters": len(sizes),
        "elliptic_cluster_max": max(sizes) if sizes else 0,
        "elliptic_cluster_mean": float(np.mean(sizes)) if sizes else 0.0,
        "elliptic_cluster_max_d": max(extents) if extents else 0.0,
        "elliptic_cluster_sizes": sizes, "elliptic_cluster_extents_d": extents,
    }
