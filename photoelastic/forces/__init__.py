"""Contact forces inverted from the fringes, and each disk's force and torque balance."""

from __future__ import annotations

from photoelastic.forces.invert import contact_forces

__all__ = ["contact_forces"]
