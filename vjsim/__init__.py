"""vjsim: virtual-joint optimisation and MuJoCo validation of grid pick-and-place programs."""

from .errors import EnvironmentUnsupported, InputError, VjsimError
from .robots import Robot, load_robot, robot_names

__version__ = "0.1.0"

__all__ = ["EnvironmentUnsupported", "InputError", "Robot", "VjsimError", "__version__", "load_robot", "robot_names"]
