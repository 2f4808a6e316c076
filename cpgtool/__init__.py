"""cpgtool: the integrated programmable central pattern generator with bounded output.

Pasandi, Sadeghian, Keshmiri, Pucci. The oscillator equations as implemented are in
``oscillator.md``; see the README for the command-line tools.
"""

from cpgtool.core.conditions import MotionCheck, check_motion, minimum_period
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import OscillatorModel, oscillator_model
from cpgtool.core.reference_timeline import ReferenceTimeline, Segment
from cpgtool.core.version import __version__
from cpgtool.engine.integrator import Integrator, Trajectory, integrate
from cpgtool.engine.online import OnlineCPG
from cpgtool.library.store import MotionLibrary
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulation import SimulationResult, simulate
from cpgtool.runs.validate import validate

__all__ = [
    "__version__", "CpgtoolError", "Gains", "Integrator", "JointLimits", "Motion", "MotionCheck",
    "MotionLibrary", "OnlineCPG", "OscillatorModel", "ReferenceTimeline", "Schedule",
    "Segment", "SimulationResult", "Trajectory", "check_motion", "integrate", "minimum_period",
    "oscillator_model", "simulate", "state_from_robot", "validate",
]
