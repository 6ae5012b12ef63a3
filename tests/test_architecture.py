"""The import direction docs/architecture.md draws: no cycle among the modules, controllers/ knows
nothing of the testbench, and only the entry point imports the command line."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("wipmj", "controllers")


def modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _type_checking_only(node) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports(path: Path, known) -> set[str]:
    """The modules of ours that path imports at run time, at module level or inside functions
    (`from pkg import sub` is an import of pkg.sub; an `if TYPE_CHECKING:` block is none)."""
    found = set()

    def visit(node):
        if _type_checking_only(node):
            return
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                found.add(sub if sub in known else node.module)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text()))
    return {m for m in found if m in known}


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports(path, known) - {name} for name, path in known.items()}


def cycle(g: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of g (as a path back to its start), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def walk(v):
        state[v] = 1
        path.append(v)
        for w in sorted(g[v]):
            if state.get(w) == 1:
                return path[path.index(w) :] + [w]
            if w not in state and (found := walk(w)):
                return found
        state[v] = 2
        path.pop()
        return None

    for v in sorted(g):
        if v not in state and (found := walk(v)):
            return found
    return None


def test_no_module_imports_another_that_imports_it_back():
    assert cycle(graph()) is None, " -> ".join(cycle(graph()))


def test_the_cycle_finder_finds_one():
    # The check above could pass by finding nothing: an import of the loop from the mixer it calls
    # (the kind of edge runner <-> metrics was) closes a cycle.
    g = graph()
    g["wipmj.robot.mixer"] = g["wipmj.robot.mixer"] | {"wipmj.loop.runner"}
    found = cycle(g)
    assert found is not None and found[0] == found[-1] and {"wipmj.robot.mixer", "wipmj.loop.runner"} <= set(found)


def test_controllers_import_nothing_of_the_testbench():
    g = graph()
    leaks = {m: sorted(d for d in deps if d.split(".")[0] != "controllers") for m, deps in g.items()}
    assert {m: d for m, d in leaks.items() if m.startswith("controllers") and d} == {}


# The subpackages, each importing only from those before it (and from wipmj's top-level modules).
PACKAGE_ORDER = ("controllers", "wipmj.robot", "wipmj.loop", "wipmj.logs", "wipmj.studies")


def package(module: str) -> str | None:
    return next((p for p in PACKAGE_ORDER if module == p or module.startswith(p + ".")), None)


def backward_imports(g: dict[str, set[str]]) -> list[str]:
    """The imports of g from a subpackage into one after it in PACKAGE_ORDER."""
    return [
        f"{m} -> {d}" for m, deps in sorted(g.items()) for d in sorted(deps)
        if package(m) and package(d) and PACKAGE_ORDER.index(package(d)) > PACKAGE_ORDER.index(package(m))
    ]  # fmt: skip


def test_the_subpackages_import_one_way():
    assert backward_imports(graph()) == []


def test_the_package_order_check_finds_a_backward_import():
    # The mixer (robot) calling into the loop would be one.
    g = graph()
    g["wipmj.robot.mixer"] = g["wipmj.robot.mixer"] | {"wipmj.loop.engine"}
    assert backward_imports(g) == ["wipmj.robot.mixer -> wipmj.loop.engine"]


@pytest.mark.parametrize("entry", ["wipmj.cli"])
def test_only_the_entry_point_imports_the_command_line(entry):
    assert sorted(m for m, deps in graph().items() if entry in deps) == ["wipmj.__main__"]


def layers(g: dict[str, set[str]]) -> dict[int, list[str]]:
    """Modules by layer: a module's layer is one more than the highest of what it imports."""
    level: dict[str, int] = {}

    def of(m):
        if m not in level:
            level[m] = 1 + max((of(d) for d in g[m]), default=-1)
        return level[m]

    out: dict[int, list[str]] = {}
    for m in sorted(g):
        out.setdefault(of(m), []).append(m)
    return out


if __name__ == "__main__":  # the layers drawn in docs/architecture.md: python -m tests.test_architecture
    for layer, names in sorted(layers(graph()).items()):
        print(f"{layer:2d}  {' '.join(n.removeprefix('wipmj.') for n in names)}")


def test_the_layers_in_architecture_md_are_the_codes():
    drawn = (ROOT / "docs" / "architecture.md").read_text()
    for layer, names in layers(graph()).items():
        assert f"{layer:2d}  {' '.join(n.removeprefix('wipmj.') for n in names)}\n" in drawn, layer


# MuJoCo's own C pointers (MjModel._address, MjData._address: ../shared/PERF-NOTES.md), the one
# underscored attribute of another object the loops may read.
FOREIGN_ALLOWED = {"_address"}


def foreign_private_reads(path: Path) -> list[str]:
    """`obj._name` in path where obj is not self: another object's private attribute."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            owner = node.value
            if not (isinstance(owner, ast.Name) and owner.id in ("self", "cls")) and node.attr not in FOREIGN_ALLOWED:
                found.append(f"{path.name}:{node.lineno} {ast.unparse(node)}")
    return found


@pytest.mark.parametrize("name", ["engine.py", "runner.py"])
def test_the_loops_read_no_other_objects_private_attributes(name):
    assert foreign_private_reads(ROOT / "wipmj" / "loop" / name) == []
