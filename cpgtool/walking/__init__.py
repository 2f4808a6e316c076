"""Walking: everything that knows about stance feet, gaits and zero moment points, in one
package above the generic layers, which reach it only through the ``biped`` robot kind
(:mod:`cpgtool.walking.kind`, :mod:`cpgtool.library.robot_kinds`).

Its own order, each room importing only the rooms below it (an import-linter contract):

* :mod:`~cpgtool.walking.kind`: the names the generic layers look up;
* :mod:`~cpgtool.walking.figures`: Figs. 11-15 of a walking run, a walker's closed-loop
  figures;
* :mod:`~cpgtool.walking.hooks`: a commanded gait in a schedule, the transitions' check, the
  joint torques and URDF joints along a run, the switching figure's panels;
* :mod:`~cpgtool.walking.robustness_cases`: friction, pushes and the push ladder;
* :mod:`~cpgtool.walking.closed_loop`: the walker in MuJoCo, planned or with the CPG online;
* :mod:`~cpgtool.walking.control`: the walker's controller (feedforward, balance, swing foot,
  capture point);
* :mod:`~cpgtool.walking.walks`: the stance rule and the zero moment point along a run, and
  commanded walks through a gait family;
* :mod:`~cpgtool.walking.design`: gait design (seed, NLP, acceptance check, standing),
  transitions, the family's nodes, and the library builder ``biped_gaits``;
* :mod:`~cpgtool.walking.gaits`: a gait as data (design, mirror symmetry, support polygon);
* :mod:`~cpgtool.walking.model` (the seven-link biped's coordinates and dynamics) and
  :mod:`~cpgtool.walking.gait_family` (gaits at any (L, T), as data).
"""
