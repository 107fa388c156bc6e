"""Reference trajectories (world z-up) with closed-form derivatives."""

from flightstack.reference.helix import Helix
from flightstack.reference.lemniscate import Lemniscate

__all__ = ["Helix", "Lemniscate"]
