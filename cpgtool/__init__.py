"""cpgtool: the integrated programmable central pattern generator with bounded output.

Pasandi, Sadeghian, Keshmiri, Pucci. The oscillator equations as implemented are in
``oscillator.md``; see the README for the command-line tools.
"""

from .conditions import MotionCheck, check_motion, minimum_period
from .errors import CpgtoolError
from .gains import Gains
from .initial_state import state_from_robot
from .integrate import Integrator, Segment, Trajectory, integrate
from .library import MotionLibrary
from .limits import JointLimits
from .motion import Motion
from .online import OnlineCPG
from .oscillator import OscillatorModel, oscillator_model
from .schedule import Schedule
from .simulation import SimulationResult, simulate
from .validate import validate

__version__ = "0.1.0"

__all__ = [
    "CpgtoolError", "Gains", "Integrator", "JointLimits", "Motion", "MotionCheck",
    "MotionLibrary", "OnlineCPG", "OscillatorModel", "Schedule", "Segment", "SimulationResult",
    "Trajectory", "check_motion", "integrate", "minimum_period", "oscillator_model", "simulate",
    "state_from_robot", "validate",
]
