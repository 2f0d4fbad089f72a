"""The layout's import rules (docs/layout.md), read from the source with ``ast``.

Every import counts, also one inside a function (a cycle broken only by a late import is
still a cycle of the design):

* no cycle among the modules of ``pshell``, ``continuation`` and ``stability``;
* ``continuation`` and ``stability`` import nothing of ``pshell`` (they know no shells);
* no job imports another job (``pshell.jobs.checkpoint``, the checkpoint files both
  stateful jobs write, is a helper, not a job);
* the model layers (``pshell.shell``, ``pshell.problems``, ``pshell.analysis``) import
  nothing of the jobs, sweeps, plots or the CLI.

Plain ``ast`` on the files: no imports are executed, well under a second.
"""

from __future__ import annotations

import ast
import os

import pytest

from conftest import ROOT

PACKAGES = ("pshell", "continuation", "stability")


def _modules() -> dict[str, str]:
    """Dotted module name -> file, for every module of :data:`PACKAGES`."""
    mods = {}
    for pkg in PACKAGES:
        for folder, _dirs, files in os.walk(os.path.join(ROOT, pkg)):
            for name in files:
                if name.endswith(".py"):
                    rel = os.path.relpath(os.path.join(folder, name), ROOT)[:-3]
                    dotted = rel.replace(os.sep, ".").removesuffix(".__init__")
                    mods[dotted] = os.path.join(folder, name)
    return mods


def _graph() -> dict[str, set[str]]:
    """Module -> the modules of :data:`PACKAGES` it imports (anywhere in the file)."""
    mods = _modules()
    graph = {}
    for mod, path in mods.items():
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), filename=path)
        package = mod if path.endswith("__init__.py") else mod.rpartition(".")[0]
        deps = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                if node.level:  # "from .x import y": relative to the module's package
                    base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                    target = f"{base}.{node.module}" if node.module else base
                else:
                    target = node.module
                for alias in node.names:  # "from pkg import module" names a module
                    sub = f"{target}.{alias.name}"
                    deps.add(sub if sub in mods else target)
            elif isinstance(node, ast.Import):
                deps.update(alias.name for alias in node.names)
        graph[mod] = {d for d in deps if d in mods and d != mod}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The cycles a depth-first search meets (empty for an acyclic graph)."""
    state, stack, found = {}, [], []

    def visit(u):
        state[u] = "open"
        stack.append(u)
        for v in sorted(graph[u]):
            if state.get(v) == "open":
                found.append(stack[stack.index(v):] + [v])
            elif v not in state:
                visit(v)
        stack.pop()
        state[u] = "done"

    for mod in sorted(graph):
        if mod not in state:
            visit(mod)
    return found


GRAPH = _graph()


def test_the_graph_sees_the_package():
    # a parse that missed the imports would pass every rule below
    assert len(GRAPH) > 40
    assert "pshell.shell.model" in GRAPH["pshell.problems.collapse"]
    assert "pshell.sweeps.collapse" in GRAPH["pshell.sweeps.merge"]
    # relative imports count too ("from .bordered import ..." in continuation)
    assert any(d.startswith("continuation.") for d in GRAPH["continuation.arclength"])


def test_the_cycle_check_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    assert _cycles(GRAPH) == []


@pytest.mark.parametrize("pkg", ["continuation", "stability"])
def test_generic_packages_know_no_shells(pkg):
    bad = {m: sorted(d for d in deps if d.startswith("pshell"))
           for m, deps in GRAPH.items() if m.startswith(pkg + ".") or m == pkg}
    assert not any(bad.values()), bad


def test_no_job_imports_another_job():
    jobs = {m for m in GRAPH if m.startswith("pshell.jobs.")} - {"pshell.jobs.checkpoint"}
    bad = {m: sorted(GRAPH[m] & jobs) for m in jobs if GRAPH[m] & jobs}
    assert not bad, bad


def test_model_layers_import_no_front_end():
    front = ("pshell.jobs", "pshell.sweeps", "pshell.plots", "pshell.cli", "pshell.demo")
    bad = {m: sorted(d for d in deps if d.startswith(front))
           for m, deps in GRAPH.items()
           if m.startswith(("pshell.shell", "pshell.problems", "pshell.analysis"))}
    assert not any(bad.values()), bad
