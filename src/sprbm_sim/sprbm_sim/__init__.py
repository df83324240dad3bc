"""sprbm_sim: the SPRBM model, its recursive multibody dynamics and the closed-loop plant.

ROS-free: nothing here imports rclpy (the simulator node lives in sprbm_sim.ros.simulator).
"""
from .api import (Articulated, G_thetaI, Run, articulated_dynamics, bias_force, body_velocities,
                  closure_jacobian, closure_rank, closure_residual, independent_map,
                  independent_values, joint_angle, joint_rate, kinematics, kinetic_energy, mass_properties,
                  mass_matrix, move_independent, neutral_configuration, reference_configuration,
                  set_bus_pose, set_joint, simulate, solve_closure, system_momentum, table2_state,
                  velocity_from_independent, warm_up)
from .data import Data
from .model import DEFAULT_MODEL, Model, ModelError, load_model
from .plant import (ClosureError, NonFiniteStateError, Plant, SimulationError,
                    SingularConfigurationError)

__all__ = [n for n in dir() if not n.startswith("_")]
