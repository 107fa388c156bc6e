"""Reference trajectories (world z-up) with closed-form derivatives."""

from flightstack.reference.helix import Helix

__all__ = ["Helix"]
