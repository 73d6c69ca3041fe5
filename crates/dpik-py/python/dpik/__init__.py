"""dpik: distributed, dynamic-programming kinematic inversion for modular robots.

Every joint of a chain or tree has its own processing unit (PCU) that talks only
to its neighbours with constant-size messages; each control tick is still the
exact optimum of the centralized weighted damped least squares

    min_q̇  Σ_t ‖θ̄_t − H_t J_t q̇‖²_{W_t} + Σ_i μ_i q̇_i².

Conventions: the world frame is the robot's root link frame; joint vectors follow
``robot.joint_names``; poses are 4×4 homogeneous transforms (m); twists and task
rows are angular-first ``[ω; v]`` (rad/s, m/s) in world axes.

    >>> import dpik, numpy as np
    >>> robot = dpik.Robot.default()
    >>> task = dpik.Task("left_hand", kind="position")
    >>> qdot = dpik.solve_velocity(robot, robot.neutral(), [task], [np.array([0.0, 0.0, 0.1])])
    >>> qdot.shape == (robot.dof,)
    True
"""

from . import errors
from ._dpik import (
    DEFAULT_DAMPING,
    DOWN_MESSAGE_BYTES,
    UP_MESSAGE_BYTES,
    Geometry,
    Robot,
    Runtime,
    Scene,
    Task,
    Trajectory,
    __version__,
    solve_velocity,
    solve_velocity_reference,
    split_modules,
)
from .errors import *  # noqa: F401,F403  (the exception classes)

__all__ = [
    "Robot",
    "Task",
    "Runtime",
    "Trajectory",
    "Scene",
    "Geometry",
    "solve_velocity",
    "solve_velocity_reference",
    "split_modules",
    "DEFAULT_DAMPING",
    "UP_MESSAGE_BYTES",
    "DOWN_MESSAGE_BYTES",
    "errors",
    "__version__",
] + errors.__all__
