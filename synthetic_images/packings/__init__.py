"""Disk packings with exact ground truth: touching lattices, jammed packings, planted chains.

Every generator returns a :class:`Packing`: disks, contacts (with contact points and the
force on disk i by j, newtons), walls, the box and the external point loads, all in
image pixels (x = column, y = row, y down) and in the column names of
``photoelastic.schema``.

Force model of :func:`jammed`: harmonic soft disks (energy k/2 overlap^2) in a walled box,
minimised by L-BFGS (a small numpy implementation) and compressed until the mean overlap
reaches its target. The normal forces k x overlap are then corrected by the minimal-norm
change that balances every disk to round-off (the minimiser leaves ~1e-3 of a typical
force; when that change would make a contact tensile, the packing is first minimised
further, to ~1e-6), and contacts this would still make tensile are opened. With
``friction=True`` (the default) a random self-stress of the frictional network (zero net
force and torque on every disk) adds tangential forces within Coulomb's |f_t| <= mu f_n.
External loads are applied along a quasi-static path of the linear elastic contact
network (positions kept; contacts open, or slide on the Coulomb cone, as the load grows):
relaxing soft disks under a point load far above their pressure would let the loaded disk
sink through the packing. Loads act through the loaded disk's centre, so they exert no torque.

Physical scenes (``jammed(gravity=..., free_surface=..., z_target=..., loads=[segment])``,
:mod:`.static`): the packing settled under its weight, a free surface, line loads (rigid
bars), thinned nearly isostatic frictional networks, the loads carried by the frictional
elastic response of :mod:`.response` (body forces, bars).
"""

from __future__ import annotations

from synthetic_images.packings.bars import (
    SEGMENT,
    resolve_segments,
)
from synthetic_images.packings.base import (
    BALANCE_TOL,
    CHAIN,
    CHAIN_ORDER,
    CONTACT_COLS,
    LOAD_COLS,
    Packing,
    empty_contacts,
    empty_loads,
    geometric_contacts,
    honeycomb,
    square,
    triangular,
)
from synthetic_images.packings.jammed import (
    jammed,
)
from synthetic_images.packings.mechanics import (
    WEIGHT,
    equilibrium_matrix,
    force_balance,
)
from synthetic_images.packings.planted import (
    CHAIN_FORCE,
    contact_geometry,
    plant_chains,
)
from synthetic_images.packings.static import (
    coordination,
)

__all__ = [
    "BALANCE_TOL",
    "CONTACT_COLS",
    "LOAD_COLS",
    "CHAIN",
    "CHAIN_ORDER",
    "empty_contacts",
    "empty_loads",
    "Packing",
    "geometric_contacts",
    "triangular",
    "square",
    "honeycomb",
    "force_balance",
    "equilibrium_matrix",
    "jammed",
    "contact_geometry",
    "CHAIN_FORCE",
    "plant_chains",
    "WEIGHT",
    "SEGMENT",
    "coordination",
    "resolve_segments",
]
