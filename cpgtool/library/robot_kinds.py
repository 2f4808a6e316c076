"""Kinds of robot beyond the arm: what a package above the generic layers (walking, or a
user's own) offers them, found by name and loaded only when a run needs it.

A library's *kind* follows from the builder its metadata records (``arm_paths`` and
``arm_circles`` make an ``arm``; a library with no builder is plain ``joints``). Any other
builder belongs to a :class:`RobotKind` that a package registers under the entry-point group
``cpgtool.robot_kinds`` (cpgtool's own walking package registers ``biped`` in
``pyproject.toml``)::

    [project.entry-points."cpgtool.robot_kinds"]
    biped = "cpgtool.walking.kind:BIPED"

A kind is data: its builders and its *hooks*, each a ``"module:attribute"`` string imported
on first use, so that reading a library never imports the walking code, and the generic
layers, which look hooks up by name (:func:`kind_hook`), never import the package that fills
them. The hooks a generic layer asks for, and what it does without one:

* ``commanded_motion(segment_fields, library) -> (planner, command, motion)``: a schedule
  segment's ``motion = {...}`` table (without it, a table is refused);
* ``transition_rows(schedule, progress) -> list[dict]``: ``validate``'s check of the
  transitions a schedule plays (without it, none);
* ``joint_torques(result) -> (N, k) array``: the effort of ``[comparison]`` (without it,
  ``[comparison]`` is refused);
* ``urdf_joint_samples(result) -> JointSamples``: the run in the URDF's joints for
  ``export ros2`` (without it, the library's joints are the URDF's);
* ``figures(result, out, progress) -> list[Path]``: ``report``'s figure set (without it,
  joints against time);
* ``switching_panels(result) -> [(label, values, zero_line)]``: panels the switching figure
  adds (without it, none);
* ``closed_loop``: a module with ``KIND`` and ``setup(result, settings)`` (without it, the
  arm's computed torque), and ``closed_loop_figures(res, out)`` for its figures;
* ``robustness_cases(setup)``, ``push_ladder(setup)``, ``ladder_summary(rows)``: the
  kind's cases of ``cpgtool robustness`` (without them, an arm's payload case).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from functools import cache
from importlib.metadata import entry_points

from cpgtool.core.errors import CpgtoolError

#: the entry-point group a package registers its kinds under
ENTRY_POINT_GROUP = "cpgtool.robot_kinds"
#: the builders of the arm, which the generic layers serve themselves
ARM_BUILDERS = ("arm_paths", "arm_circles")


@dataclass(frozen=True)
class RobotKind:
    """A kind of robot: its name, its library builders (recipe ``builder`` -> the function
    that builds the library, ``"module:attribute"``) and its hooks (name ->
    ``"module:attribute"``, or ``"module"`` for a module)."""

    name: str
    builders: dict[str, str] = field(default_factory=dict)
    hooks: dict[str, str] = field(default_factory=dict)

    def hook(self, name: str):
        """The object a hook names, imported now; None when the kind has no such hook."""
        target = self.hooks.get(name)
        return None if target is None else load_target(target)


def load_target(target: str):
    """The object ``"package.module:attribute.attribute"`` names (the module for
    ``"package.module"``)."""
    module, _, attribute = target.partition(":")
    obj = importlib.import_module(module)
    for part in filter(None, attribute.split(".")):
        obj = getattr(obj, part)
    return obj


@cache
def robot_kinds() -> dict[str, RobotKind]:
    """Every registered kind by name (read once from the installed packages' metadata)."""
    kinds: dict[str, RobotKind] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        kind = ep.load()
        if not isinstance(kind, RobotKind):
            raise CpgtoolError(
                f"entry point {ep.name} = {ep.value!r} is not a RobotKind",
                field=ENTRY_POINT_GROUP,
            )
        kinds[kind.name] = kind
    return kinds


def kind_of_builder(builder: str | None) -> str:
    """The kind of a library made by ``builder``: ``arm``, a registered kind, or ``joints``."""
    if builder in ARM_BUILDERS:
        return "arm"
    for kind in robot_kinds().values():
        if builder in kind.builders:
            return kind.name
    return "joints"


def builder_function(builder: str):
    """The function a registered kind builds ``builder``'s libraries with (None if no kind
    has it)."""
    for kind in robot_kinds().values():
        if builder in kind.builders:
            return load_target(kind.builders[builder])
    return None


def registered_builders() -> tuple[str, ...]:
    """The builders of every registered kind."""
    return tuple(b for kind in robot_kinds().values() for b in kind.builders)


def kind_hook(kind: str, name: str):
    """The hook ``name`` of the kind ``kind`` (None for the arm, plain joints, or a kind
    without that hook)."""
    entry = robot_kinds().get(kind)
    return None if entry is None else entry.hook(name)
