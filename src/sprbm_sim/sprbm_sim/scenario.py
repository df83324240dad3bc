"""The paper's scenario (Section V): where the run starts and ends, how long, the control
period, the controllers' mass ratio and the bus disturbance. The simulator and the controllers
share it; every field has the paper's value as default."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Scenario:
    """The paper's scenario (Section V); every field has the paper's value as default."""

    start_state: str = "flexion"
    end_state: str = "max_extension_1"
    theta1_end: float = -0.2618
    attitude_start: tuple = (0.0, 0.2618, 0.0)   # Euler [roll, pitch, yaw], R = Rz Ry Rx
    attitude_end: tuple = (0.0, 0.0, 0.0)
    t_track: float = 10.0                        # tracking stage 0-10 s
    duration: float = 20.0                       # then the stable stage to 20 s
    dt: float = 1e-3
    mass_ratio: float = 5.0 / 6.0                # controllers' masses / Table I (diss-rate)
    disturbance_force: float = 5e-3              # N, times sin(pi t), each translational DOF
    disturbance_torque: float = 1e-3             # N m, times sin(2 pi t), each rotational DOF
    n_segments: int = 5
    independent_joints: tuple = None             # the model's subsystems (sprbm_sim.topology) when None

    def disturbance(self, t):
        """d_b on the bus, [force; torque] in the bus frame."""
        f = self.disturbance_force * np.sin(np.pi * t)
        n = self.disturbance_torque * np.sin(2 * np.pi * t)
        return np.array([f, f, f, n, n, n])
