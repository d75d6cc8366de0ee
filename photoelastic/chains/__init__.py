"""Observed force chains: grain rules on the strong network, and image ridges."""

from __future__ import annotations

from photoelastic.chains.extract import PETERS_RULE, network_chains, observed_chains, strong_network
from photoelastic.chains.ridges import ridge_chains, ridge_mask

__all__ = [
    "observed_chains", "network_chains", "strong_network", "ridge_chains", "ridge_mask",
    "PETERS_RULE",
]
