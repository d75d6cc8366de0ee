"""Contact forces inverted from the fringes, and each disk's force and torque balance."""

from __future__ import annotations

from photoelastic.forces.invert import ForceFit, contact_forces, fit_contact_forces
from photoelastic.forces.residual import residual_image, residual_picture

__all__ = ["ForceFit", "contact_forces", "fit_contact_forces", "residual_image",
           "residual_picture"]
