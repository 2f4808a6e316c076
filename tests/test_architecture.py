"""The house: layers in folders, imports only downwards, no import cycle between modules.

The layers contract itself is import-linter's (``lint-imports`` in ``.ci/run``, the contract in
``pyproject.toml``); these tests state the same from the import graph so a failure names the
modules."""

from __future__ import annotations

import tomllib
from pathlib import Path

import grimp

#: the layers of import-linter's contract in pyproject.toml, top to bottom
LAYERS = next(
    c["layers"]
    for c in tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())[
        "tool"
    ]["importlinter"]["contracts"]
    if c["type"] == "layers"
)


def _graph():
    return grimp.build_graph("cpgtool", include_external_packages=False)


def _layer(module: str) -> int | None:
    for i, layer in enumerate(LAYERS):
        if module == layer or module.startswith(layer + "."):
            return i
    return None


def test_every_module_lives_in_a_layer_and_imports_only_downwards():
    graph = _graph()
    upward = []
    for module in graph.modules:
        here = _layer(module)
        if module in ("cpgtool", "cpgtool.__main__"):
            continue
        assert here is not None, f"{module} is in no layer"
        for target in graph.find_modules_directly_imported_by(module):
            there = _layer(target)
            if target == "cpgtool":
                upward.append((module, target))
            elif there is not None and there < here:
                upward.append((module, target))
    assert not upward, f"imports upwards (or of the package root): {upward}"


def test_no_import_cycle_between_modules():
    graph = _graph()
    edges = {m: set(graph.find_modules_directly_imported_by(m)) for m in graph.modules}
    state: dict[str, int] = {}
    cycles = []

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(path[path.index(nxt) :] + [nxt] if nxt in path else [node, nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for module in sorted(edges):
        if module not in state and module != "cpgtool":
            visit(module, [module])
    cycles = [c for c in cycles if "cpgtool" not in c]
    assert not cycles, f"import cycles: {cycles[:5]}"


def test_the_kind_of_a_library_is_resolved_once_and_every_hook_of_a_kind_resolves():
    """The biped kind comes from the installed entry point; every hook it names imports and
    is callable (or a module); the arm and plain joints have none, and the generic layers fall
    back to their own (the arm's closed loop, the joints figure)."""
    import types

    from cpgtool.closed_loop import arm as closed_loop_arm
    from cpgtool.closed_loop.run import closed_loop_module
    from cpgtool.library.robot_kinds import kind_hook, kind_of_builder, robot_kinds
    from cpgtool.library.store import MotionLibrary
    from cpgtool.reports.report import figure_set, joint_figures

    root = Path(__file__).resolve().parents[1] / "libraries"
    iiwa, biped = (MotionLibrary.load(root / f"{n}.h5") for n in ("iiwa", "biped"))
    assert iiwa.metadata["builder"] == "arm_circles" and iiwa.kind == "arm"  # the alias
    assert biped.kind == "biped" == kind_of_builder("biped_gaits")
    assert MotionLibrary("hand", "r", iiwa.limits, list(iiwa)).kind == "joints"
    kind = robot_kinds()["biped"]
    for name in kind.hooks:
        obj = kind.hook(name)
        assert callable(obj) or isinstance(obj, types.ModuleType), name
        assert obj.__module__.startswith("cpgtool.walking") if callable(obj) else True
    assert closed_loop_module("biped").KIND == "walker"
    for other in ("arm", "joints"):
        assert closed_loop_module(other) is closed_loop_arm
        assert kind_hook(other, "figures") is None
    assert figure_set("joints") is joint_figures


def test_the_generic_layers_never_name_walking():
    """Below walking nothing imports it (import-linter) and nothing names it in a lazy import
    either: the generic layers reach walking only through the robot kind's hooks."""
    import re

    root = Path(__file__).resolve().parents[1] / "cpgtool"
    below = [
        p
        for p in root.rglob("*.py")
        if p.relative_to(root).parts[0]
        not in ("walking", "reports", "cli.py", "entry_point.py", "__main__.py")
    ]
    offenders = [
        str(p.relative_to(root))
        for p in below
        if re.search(r"^\s*(from|import) cpgtool\.walking", p.read_text(), re.M)
    ]
    assert not offenders, offenders


def test_the_readme_layout_table_names_every_module_and_only_modules():
    import re

    root = Path(__file__).resolve().parents[1]
    rows = [
        line
        for line in (root / "docs" / "layout.md").read_text().splitlines()
        if line.startswith("| `cpgtool/") and "/` |" in line.split("|")[1] + "|"
    ]
    assert len(rows) >= 10
    for row in rows:
        folder = root / re.search(r"`(cpgtool/[a-z_/]+?)/`", row).group(1)
        named = set(re.findall(r"`([a-z_0-9]+)`", row.split("|")[2]))
        present = {p.stem for p in folder.glob("*.py") if p.stem != "__init__"}
        assert named == present, (folder.name, sorted(named - present), sorted(present - named))


def test_ci_runs_exactly_the_readme_test_command():
    root = Path(__file__).resolve().parents[1]
    ci = (root / ".ci" / "run").read_text().strip().splitlines()[-1].strip()
    readme = (root / "README.md").read_text()
    assert f"    {ci}\n" in readme, ci
    for check in ("ruff check .", "ruff format --check .", "lint-imports", "mypy", "pytest"):
        assert check in ci, check
