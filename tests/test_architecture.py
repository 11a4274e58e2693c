"""The import graph of the package: layers import only downwards (README, Architecture).

Every ``import`` and ``from ... import`` of a ``skillplan`` module, at module level or
inside a function, type-checking imports included, read from the source with ``ast``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import skillplan

PACKAGE = Path(skillplan.__file__).parent

LAYERS = [
    # shared plumbing: checks, paths, file schemas, atomic writes, timing, devices, Ray
    {
        "_checks",
        "_options",
        "_paths",
        "_schema",
        "_types",
        "_validation",
        "io",
        "report",
        "timing",
        "devices",
        "backend",
    },
    {"distributions"},
    {"fitting"},
    {"losses"},
    {"propagation"},
    {"planning"},
    {"solvers"},
    {"tasks", "skills"},
    {"reproduce", "bench"},
    {"cli"},
]
"""The layers, lowest first, by the first name under ``skillplan``; ``viz`` draws for the
tasks and skills and is imported by nothing numeric (layers 0-6)."""

SKILL_ROOMS = [{"objects"}, {"sim"}, {"data"}, {"model", "scenes"}, {"plan"}]
"""The sub-packages of ``skills``, lowest first (``skills/__init__.py``): each imports only
those before it; ``model`` and ``scenes`` stand side by side and import neither."""

KNOWN_CYCLES = {
    frozenset({"skillplan.solvers.drake", "skillplan.solvers.gradient"}),
    frozenset({"skillplan.tasks.arm.config", "skillplan.tasks.arm.goal"}),
    frozenset({"skillplan.cli", "skillplan.cli.bench"}),
}
"""Import circles that exist today, all through imports deferred into a function: the SLSQP
solver handing a Drake backend over, the arm settings running the torch checks last, and
``bench cli`` reading the command list off the app; a new one fails the test."""


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The ``skillplan`` modules that module ``name`` imports (a package's ``__init__``
    only where the import names the package itself, not one of its submodules)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([node.module] if node.module else []))
            subs = {f"{base}.{a.name}" for a in node.names} & MODULES.keys()
            found |= subs or {base}
    return {m for m in found if m in MODULES and m != name}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(module: str) -> int | None:
    top = module.split(".")[1] if "." in module else None
    return next((i for i, names in enumerate(LAYERS) if top in names), None)


def test_every_module_has_a_layer():
    tops = {m.split(".")[1] for m in MODULES if "." in m} - {"viz"}
    assert tops <= set().union(*LAYERS), tops - set().union(*LAYERS)


def _room(module: str) -> int | None:
    parts = module.split(".")
    if parts[:2] != ["skillplan", "skills"] or len(parts) < 3:
        return None
    return next((i for i, names in enumerate(SKILL_ROOMS) if parts[2] in names), None)


def test_skill_rooms_import_only_downwards():
    wrong = [
        (m, d)
        for m, deps in GRAPH.items()
        for d in deps
        if _room(m) is not None
        and _room(d) is not None
        and (_room(d) > _room(m) or (_room(d) == _room(m) and d.split(".")[2] != m.split(".")[2]))
    ]
    assert not wrong, wrong


def test_every_skill_module_has_a_room():
    loose = [m for m in MODULES if m.startswith("skillplan.skills.") and _room(m) is None]
    assert not loose, loose


def test_layers_import_only_downwards():
    wrong = [
        (m, d)
        for m, deps in GRAPH.items()
        for d in deps
        if _layer(m) is not None and _layer(d) is not None and _layer(d) > _layer(m)
    ]
    assert not wrong, wrong


def test_nothing_imports_the_command_line():
    wrong = [
        (m, d)
        for m, deps in GRAPH.items()
        for d in deps
        if d.startswith("skillplan.cli") and not m.startswith("skillplan.cli")
    ]
    assert not wrong, wrong


def test_numerics_never_import_viz():
    wrong = [
        (m, d)
        for m, deps in GRAPH.items()
        for d in deps
        if d.startswith("skillplan.viz") and (_layer(m) is not None and _layer(m) <= 6)
    ]
    assert not wrong, wrong


def _cycles() -> list[frozenset[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(frozenset(component))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    return out


def test_no_new_import_cycle():
    new = [sorted(c) for c in _cycles() if c not in KNOWN_CYCLES]
    assert not new, new


def test_the_graph_is_read():
    """Against imports known to be there (so an empty graph cannot pass)."""
    assert "skillplan.planning" in GRAPH["skillplan.solvers.cem"]
    assert "skillplan.skills.plan.problem" in GRAPH["skillplan.skills.plan.planner"]
    assert "skillplan.skills.objects.geometry" in GRAPH["skillplan.skills.scenes.goals"]
    assert frozenset({"skillplan.cli", "skillplan.cli.bench"}) in _cycles()


ROOT = PACKAGE.parent


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _is_module(dotted: str) -> bool:
    """Whether ``dotted`` names a module or package of this repository."""
    path = ROOT.joinpath(*dotted.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _private_imports(source: str, name: str, is_init: bool) -> list[str]:
    """``from M import _x`` in the source of module ``name``, and ``from M import x as _x``
    where ``M.x`` is not a module (binding a module to a private name, as the CLI
    registers its commands, is fine); a package's ``__init__`` may take any name from
    its own submodules."""
    package = name if is_init else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.ImportFrom) or node.module == "__future__":
            continue
        base = node.module or ""
        if node.level:
            parent = package.split(".")[: len(package.split(".")) - node.level + 1]
            base = ".".join(parent + ([node.module] if node.module else []))
        if is_init and base.startswith(f"{package}."):
            continue
        for alias in node.names:
            aliased = alias.asname is not None and _is_private(alias.asname)
            if _is_private(alias.name) or (aliased and not _is_module(f"{base}.{alias.name}")):
                found.append(f"{name}:{node.lineno}: from {base} import {alias.name}")
    return found


def test_no_private_name_is_imported_across_modules():
    """A name with one leading underscore stays in its module: one that another module
    needs is public (in its module's ``__all__``), or lives where it is used."""
    found = []
    for path in sorted([*PACKAGE.rglob("*.py"), *(ROOT / "tests").rglob("*.py")]):
        parts = path.relative_to(ROOT).with_suffix("").parts
        is_init = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if is_init else parts)
        found += _private_imports(path.read_text(), name, is_init)
    assert not found, "\n".join(found)


def test_the_private_import_check_sees_one():
    """The check flags a private name, a function bound to a private name and a relative
    import, and lets a module bound to a private name and an ``__init__`` re-export pass."""
    source = (
        "from __future__ import annotations\n"
        "from skillplan.skills.sim.sampling import _secret\n"
        "from skillplan.skills.data.dataset import write_shard as _write\n"
        "from ._truncated_1d import _hidden\n"
        "from skillplan.cli import bench as _bench\n"
    )
    found = _private_imports(source, "skillplan.distributions.truncated", is_init=False)
    assert [f.split(": ", 1)[1] for f in found] == [
        "from skillplan.skills.sim.sampling import _secret",
        "from skillplan.skills.data.dataset import write_shard",
        "from skillplan.distributions._truncated_1d import _hidden",
    ]
    reexport = "from skillplan.viz._checks import _lift\n"
    assert _private_imports(reexport, "skillplan.viz", is_init=True) == []
    assert _private_imports(reexport, "skillplan.viz.beliefs", is_init=False)


def test_task_packages_export_their_task_modules_names():
    """Each task package's lazy exports are its ``task`` module's ``__all__``, no more and no
    fewer, and a name outside them is refused."""
    import importlib

    import pytest

    from skillplan.tasks import TASKS

    for name in TASKS:
        package = importlib.import_module(f"skillplan.tasks.{name}")
        task = importlib.import_module(f"skillplan.tasks.{name}.task")
        assert sorted(package.__all__) == sorted(task.__all__), name
        assert dir(package) == sorted(task.__all__)
        assert package.run is task.run
        with pytest.raises(AttributeError, match="has no attribute 'nothing'"):
            package.nothing  # noqa: B018
