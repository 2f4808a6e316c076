"""cpgtool: the integrated programmable central pattern generator with bounded output.

Pasandi, Sadeghian, Keshmiri, Pucci. The oscillator equations as implemented are in
``oscillator.md``; see the README for the command-line tools.

The public names below are imported on first use (PEP 562), so ``import cpgtool`` and the
command line's start are cheap and a Ctrl-C while the heavy libraries load is an ordinary
interrupt (exit status 130), not a traceback.
"""

from __future__ import annotations

import importlib

_PUBLIC = {
    "MotionCheck": "cpgtool.core.conditions",
    "check_motion": "cpgtool.core.conditions",
    "minimum_period": "cpgtool.core.conditions",
    "CpgtoolError": "cpgtool.core.errors",
    "Gains": "cpgtool.core.gains",
    "state_from_robot": "cpgtool.core.initial_state",
    "JointLimits": "cpgtool.core.limits",
    "Motion": "cpgtool.core.motion",
    "OscillatorModel": "cpgtool.core.oscillator",
    "oscillator_model": "cpgtool.core.oscillator",
    "ReferenceTimeline": "cpgtool.core.reference_timeline",
    "Segment": "cpgtool.core.reference_timeline",
    "__version__": "cpgtool.core.version",
    "Integrator": "cpgtool.engine.integrator",
    "Trajectory": "cpgtool.engine.integrator",
    "integrate": "cpgtool.engine.integrator",
    "OnlineCPG": "cpgtool.engine.online",
    "MotionLibrary": "cpgtool.library.store",
    "Schedule": "cpgtool.runs.schedule",
    "SimulationResult": "cpgtool.runs.simulation",
    "simulate": "cpgtool.runs.simulation",
    "validate": "cpgtool.runs.validate",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cpgtool' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
