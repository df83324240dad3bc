"""The paper's scenario (Section V): where the run starts and ends, how long, the control
period, the controllers' mass ratio and the bus disturbance. The simulator and the controllers
share it; every field has the paper's value as default."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


# The capture's settings (stage 3): name -> (lowest, highest, what it is, with its unit). Scenario
# .check, the study spec's parameters and the graph's (sprbm_sim.ros.common.declare_scenario)
# read them here. 0 (target_spin: None) leaves the capture file's target and clamp as they are.
TARGET_SETTINGS = {
    "target_spin": (0.0, np.inf, "the target's angular rate, rad/s (default: the capture file's)"),
    "target_tumble": (0.0, 180.0, "the target's spin axis from its own axis, deg (90: end over end)"),
    "target_offset": (-1.0, 1.0, "the target's centre moved along the net port's x, m (the approach offset)"),
    "clamp_squeeze": (0.0, np.inf, "the clamp commanded this far past the contact, rad (a grip with preload)"),
}


def setting_range(lo, hi):
    """The words for a number from lo to hi (a TARGET_SETTINGS range)."""
    return f"a number from {lo:g} to {hi:g}" if np.isfinite(hi) else f"a number of at least {lo:g}"


# Fig. 6's stages: (from, to) of Table II; the paper runs stage 1 only, and leaves out the third
# (the capture: the loop closed onto the target)
STAGES = {1: ("flexion", "max_extension_1"), 2: ("max_extension_1", "max_extension_2"),
          3: ("max_extension_2", "clamp")}      # "clamp": derived from the target (contact.clamp_state)


def valid_stages(stages):
    """Fig. 6's stages a scenario can run: in order from the first (1; 1, 2; 1, 2, 3), or the
    third alone (the capture, from maximum extension 2)."""
    stages = tuple(stages)
    return bool(stages) and (stages == (3,) or stages == tuple(range(1, len(stages) + 1))) and stages[-1] in STAGES


@dataclass
class Scenario:
    """The paper's scenario (Section V); every field has the paper's value as default."""

    start_state: str = "flexion"
    end_state: str = "max_extension_1"
    theta1_end: float = -0.2618
    attitude_start: tuple = (0.0, 0.2618, 0.0)   # Euler [roll, pitch, yaw], R = Rz Ry Rx
    attitude_end: tuple = (0.0, 0.0, 0.0)
    t_track: float = 10.0                        # tracking stage 0-10 s (with stages (1, 2): 0-20 s)
    duration: float = 20.0                       # then the stable stage to 20 s
    dt: float = 1e-3
    mass_ratio: float = 5.0 / 6.0                # controllers' masses / Table I (diss-rate)
    disturbance_force: float = 5e-3              # N, times sin(pi t), each translational DOF
    disturbance_torque: float = 1e-3             # N m, times sin(2 pi t), each rotational DOF
    n_segments: int = 5
    stages: tuple = (1,)                         # Fig. 6's stages in a row (STAGES), t_track / len each
    independent_joints: tuple = None             # the model's subsystems (sprbm_sim.topology) when None
    capture: str = ""                            # a capture file (sprbm_sim.contact): a target and contact;
                                                 # with stage 3 and none, contact.STAGE3_CAPTURE
    # the capture file's target moved and spun (the capture envelope's axes, studies/capture.yaml)
    target_spin: float = None                    # rad/s, its angular rate (None: the file's angular velocity)
    target_tumble: float = 0.0                   # deg, its spin axis from its own axis (90: end over end)
    target_offset: float = 0.0                   # m, its centre moved along the port's x (approach offset)
    clamp_squeeze: float = 0.0                   # rad: the clamp's passive joint commanded this far past the
                                                 # contact (a grip with preload; contact.scenario_states)
    # the Monte Carlo's perturbations (sprbm-experiment montecarlo; None: none)
    # (sequences or arrays of numbers)
    body_scale: tuple = None                     # (nb,) the nominal model's per-body mass/inertia factors
    com_offset: tuple = None                     # (nb, 3) m, the nominal model's centre-of-mass offsets
    initial_offset: tuple = None                 # (nj,) rad, the plant's initial independent-joint angles
    ft_noise: float = 0.0                        # std of the F/T readings' noise, N m and N
    encoder_noise: float = 0.0                   # std of the encoders' noise, rad and rad/s
    noise_seed: int = 0
    # The simulation's hypotheses (HYPOTHESES below says what each setting means;
    # docs/control-design.md, "Which simulation gives Table III"): the defaults are this project's.
    bus: str = "free"
    bus_gain: float = 1.0
    disturbance_on: str = "bus"
    disturbance_stable: bool = True
    model_error: str = "all"
    ft_reading: str = "held"
    timing: str = "zoh"
    dft_inertia: str = "reduced"

    def check(self):
        """self, or a ValueError naming the field with a value outside its choices."""
        for name, (choices, _) in HYPOTHESES.items():
            value = getattr(self, name)
            if isinstance(choices, tuple) and value not in choices:
                raise ValueError(f"{name}: {value!r} is not one of {', '.join(map(str, choices))}")
        if not (self.bus_gain > 0):
            raise ValueError(f"bus_gain: must be positive, got {self.bus_gain}")
        if not isinstance(self.disturbance_stable, (bool, np.bool_)):
            raise ValueError(f"disturbance_stable: expected true or false, got {self.disturbance_stable!r}")
        for name, (lo, hi, _) in TARGET_SETTINGS.items():
            value = getattr(self, name)
            if value is None or (name != "target_spin" and value == 0.0):
                continue
            if not (np.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{name}: expected {setting_range(lo, hi)}, got {value!r}")
            if not self.captures:
                raise ValueError(f"{name}: moves a capture's target or clamp; this scenario has none (stage 3 or capture)")
            if name == "clamp_squeeze" and 3 not in tuple(self.stages):
                raise ValueError("clamp_squeeze: the clamp is stage 3's end; this scenario does not run stage 3")
        if self.target_tumble and self.target_spin is None:
            raise ValueError("target_tumble: turns the axis of target_spin, which is not given")
        if self.captures:                       # the contact's sub-steps hold the step's torques
            for name, plain in (("timing", "zoh"), ("ft_reading", "held")):
                if getattr(self, name) != plain:
                    raise ValueError(f"{name}: {getattr(self, name)} is not supported with a capture (stage 3 or "
                                     f"capture), only {plain}")
        return self

    @property
    def captures(self):
        """A target and contact in the run: a capture file, or stage 3 (contact.STAGE3_CAPTURE)."""
        return bool(self.capture) or 3 in tuple(self.stages)

    def start_configuration(self, model):
        """The simulator's q0: the start state of Table II, the bus at the origin turned to
        attitude_start."""
        from .api import set_bus_pose, table2_state
        from .spatial import euler_zyx_to_rot, rot_to_quat
        q0 = table2_state(model, self.start_state)
        return set_bus_pose(model, q0, (0, 0, 0), rot_to_quat(euler_zyx_to_rot(self.attitude_start)))

    def sensor_noise(self, model, n):
        """The sensor noise of steps 0..n (sprbm_sim.sensors.SensorNoise), zeros when off."""
        from .sensors import sensor_noise
        return sensor_noise(model, n, self.ft_noise, self.encoder_noise, self.noise_seed)

    @classmethod
    def of_stages(cls, stages, dt=1e-3, duration=None, t_track=None, **kw):
        """The scenario through Fig. 6's stages in a row (e.g. (1, 2)), 10 s each with the same
        planner, then a 10 s stable stage (t_track: 10 s per stage, duration: t_track + 10 s,
        unless given). (3,): the capture alone, from maximum extension 2 with the base joint at 0
        and the bus at rest at its desired pose, unless kw says otherwise."""
        stages = tuple(int(x) for x in stages)
        if not valid_stages(stages):
            raise ValueError(f"stages: expected 1, 1,2 or 1,2,3 (Fig. 6's stages in order) or 3 (the capture alone), "
                             f"got {','.join(map(str, stages))}")
        if stages == (3,):
            kw = dict(dict(theta1_end=0.0, attitude_start=cls.attitude_end), **kw)
        t_track = 10.0 * len(stages) if t_track is None else t_track
        duration = t_track + 10.0 if duration is None else duration
        return cls(start_state=STAGES[stages[0]][0], end_state=STAGES[stages[-1]][1], t_track=t_track,
                   duration=duration, dt=dt, stages=stages, **kw)

    def disturbance(self, t):
        """d_b on the bus, [force; torque] in the bus frame (Section V), at the time(s) t; zero where
        disturbance_on is not "bus", and in the stable stage unless disturbance_stable."""
        t = np.asarray(t, dtype=float)
        on = self.disturbance_on == "bus"
        if not self.disturbance_stable:
            on = on & (t <= self.t_track)
        f = self.disturbance_force * np.sin(np.pi * t) * on
        n = self.disturbance_torque * np.sin(2 * np.pi * t) * on
        return np.array([f, f, f, n, n, n])

    def joint_disturbance(self, t, n_joints):
        """The disturbance torque on each independent joint (disturbance_on "joints"): the paper's
        torque amplitude times sin(2 pi t), (n_joints,) per time; zero otherwise."""
        t = np.asarray(t, dtype=float)
        on = self.disturbance_on == "joints"
        if not self.disturbance_stable:
            on = on & (t <= self.t_track)
        d = self.disturbance_torque * np.sin(2 * np.pi * t) * on
        return np.multiply.outer(d, np.ones(n_joints)) if d.ndim else np.full(n_joints, float(d))


# The simulation's hypotheses: field -> (its settings: a tuple of choices, or a type; what it
# means). The experiment's options (--bus, --ft-reading, ...) and the studies' axes are made from
# this table; the first choice, or the dataclass's default, is this project's simulation.
HYPOTHESES = dict(
    bus=(("free", "held"), "the bus under Eq. (45) (free), or on its desired motion exactly (held: an ideal bus law)"),
    bus_gain=(float, "Eq. (45)'s gains K_b1, K_b2 times this (> 1: a stiffer bus law)"),
    disturbance_on=(("bus", "joints", "none"), "where the disturbance acts: on the bus (Section V), on each "
                    "independent joint (the torque amplitude), nowhere"),
    disturbance_stable=(bool, "the disturbance also in the stable stage (after the tracking stage)"),
    model_error=(("all", "links", "none"), "the controllers' model error (mass ratio, scatter) on all bodies, on "
                 "the links only (the bus exact), or none"),
    ft_reading=(("held", "consistent"), "the F/T sensors read with the last step's torques (held), or with this "
                "step's (consistent: the algebraic loop solved at each step)"),
    timing=(("zoh", "continuous"), "the controller once a step, its torques held (zoh), or at every RK4 stage "
            "(continuous)"),
    dft_inertia=(("reduced", "tree", "free", "flexion"), "the printed DFT's M_theta10,ii: Eq. (47)'s at the "
                 "measured state (reduced), the open tree's diagonal (tree), the free-floating joint inertia "
                 "(free), a constant taken at flexion (flexion)"),
)
