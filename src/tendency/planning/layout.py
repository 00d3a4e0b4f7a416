"""Index bookkeeping of the NMPC's decision and parameter vectors."""
from __future__ import annotations

import numpy as np

from tendency.planning.config import PlannerConfig
from tendency.planning.model import bicycle_rollout


class Layout:
    """Where states, inputs and parameters sit in the NLP's flat vectors.

    Decision vector: multiple shooting ``[states (N_p + 1) x 3, inputs N_c x 2]``, single shooting inputs only.
    Parameter vector: see ``p_slices`` (packed by :meth:`tendency.planning.step.StepData.build`).
    """

    def __init__(self, cfg: PlannerConfig, n_lanes: int, single: bool | None = None):
        self.N, self.Nc, self.m = cfg.horizon, cfg.control_horizon, n_lanes
        self.K = 2 * n_lanes  # obstacle slots: front and rear of each lane
        # single shooting if asked, or as configured (the SQP works on inputs only)
        self.single = (cfg.transcription == "single" or cfg.solver == "sqp") if single is None else single
        self.dt, self.wheelbase = cfg.dt, cfg.geometry.wheelbase
        # multiple shooting: states and inputs are decision variables; single shooting: inputs only
        self.nx = 2 * self.Nc if self.single else 3 * (self.N + 1) + 2 * self.Nc
        # parameters: x0 (3), u_prev (2), obstacles (K * N * 3), each obstacle's circle geometry (K * 3:
        # offset, along, scale; step.obstacle_circles), lead s (N), the lead's hard-stop points (N),
        # targets (m * 3), weights (m), road edges (2), centre of the ego's lane (1), and for the leaders of the
        # lanes a lane change enters (StepData.entered_leaders): the stopping limit at the horizon's end (1),
        # their predicted s (N) and their hard-stop points (N), each the nearest of those leaders'
        sizes = [("x0", 3), ("u_prev", 2), ("obst", self.K * self.N * 3), ("obst_circles", self.K * 3),
                 ("lead_s", self.N),
                 ("lead_stop", self.N), ("targets", 3 * self.m), ("weights", self.m), ("edges", 2),
                 ("lane_d", 1), ("target_stop", 1), ("target_lead_s", self.N),
                 ("target_lead_stop", self.N)]
        self.p_slices: dict[str, slice] = {}
        start = 0
        for name, size in sizes:
            self.p_slices[name] = slice(start, start + size)
            start += size
        self.np = start

    def speed_indices(self) -> np.ndarray:
        """(N_c,) where the speed inputs sit in the decision vector."""
        return (0 if self.single else 3 * (self.N + 1)) + np.arange(self.Nc) * 2

    def inputs(self, z: np.ndarray) -> np.ndarray:
        """Inputs (N_c, 2) of decision vector ``z``, without the states' roll-out."""
        if self.single:
            return z[: self.nx].reshape(self.Nc, 2)
        return z[3 * (self.N + 1): self.nx].reshape(self.Nc, 2)

    def unpack(self, z: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (N + 1, 3) and inputs (N_c, 2) of decision vector ``z`` (slack after ``nx`` is ignored)."""
        controls = self.inputs(z)
        if self.single:
            return bicycle_rollout(x0, self.held(controls), self.dt, self.wheelbase), controls
        return z[: 3 * (self.N + 1)].reshape(self.N + 1, 3), controls

    def pack(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        if self.single:
            return controls[: self.Nc].ravel().copy()
        return np.concatenate([states.ravel(), controls[: self.Nc].ravel()])

    def convert(self, z: np.ndarray, x0: np.ndarray, other: Layout) -> np.ndarray:
        """Decision vector ``z`` of this layout (slack ignored) in ``other``'s layout."""
        if other.single == self.single:
            return z[: self.nx].copy()
        states, controls = self.unpack(z, x0)  # single shooting: the inputs' roll-out
        return other.pack(states, controls)

    def held(self, controls: np.ndarray) -> np.ndarray:
        """(N_c, 2) inputs -> (N_p, 2): the last input is held to the end of the horizon."""
        return np.vstack([controls, np.repeat(controls[-1:], self.N - self.Nc, axis=0)])
