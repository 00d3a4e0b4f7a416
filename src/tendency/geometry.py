"""Vehicle geometry shared by the simulator, the planner and the metrics."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class VehicleGeometry:
    length: float = 5.0  # a [m]
    width: float = 2.0  # b [m]
    wheelbase: float = 2.7  # L [m], of the planner's kinematic bicycle

    @property
    def circle_offset(self) -> float:
        """Distance [m] of each collision circle's centre from the vehicle centre, along the heading (a/4)."""
        return self.length / 4.0

    @property
    def circle_radius(self) -> float:
        """Radius R [m] of the two circles that cover the box (paper Eq. 24): R^2 = (a/4)^2 + (b/2)^2."""
        return math.hypot(self.length / 4.0, self.width / 2.0)
