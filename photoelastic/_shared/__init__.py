"""Helpers more than one stage uses; private to the package."""
