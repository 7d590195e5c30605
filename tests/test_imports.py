"""The import graph (tools/import_graph.py): no cycles, and the layers point one way.

Module-level imports run at import time; a function-local import runs when its function is
called. Both are dependencies, so both count here: no two modules may import each other,
whichever way each import is written, and no two subpackages may either.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
ig = importlib.util.module_from_spec(_spec)
sys.modules["import_graph"] = ig  # dataclasses look their module up by name
_spec.loader.exec_module(ig)


def test_no_module_imports_another_that_imports_it():
    edges = ig.edges()
    assert edges, "the tool found no imports at all: it is broken"
    assert ig.module_cycles(edges) == [], "a cycle of module-level imports"
    assert ig.module_cycles(edges, include_local=True) == [], "a cycle, counting function-local imports"


def test_subpackages_form_no_cycle():
    assert ig.package_cycles(ig.edges()) == []


def test_viz_is_only_a_subscriber_and_learners_know_no_world():
    graph = ig.package_graph(ig.edges())
    into_viz = sorted(a for a, b in graph if b == "iso_mj.viz")
    assert into_viz == ["iso_mj.cli"], f"only the CLI may import viz (it subscribes viz to the runner): {into_viz}"
    from_learners = {b for a, b in graph if a == "iso_mj.learners"}
    assert not from_learners & {"iso_mj.worlds", "iso_mj.envs", "iso_mj.sim", "iso_mj.experiment", "iso_mj.viz"}
    for world_side in ("iso_mj.worlds", "iso_mj.envs", "iso_mj.sim"):
        # (iso_mj.rollout is allowed: a world's scripted policies implement its BatchPolicy)
        above = {b for a, b in graph if a == world_side} & {
            "iso_mj.learners", "iso_mj.models", "iso_mj.experiment", "iso_mj.viz", "iso_mj.cli"}
        assert not above, f"{world_side} imports {sorted(above)}: the worlds sit below them"


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = tmp_path / "iso_mj" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path


def test_the_tool_finds_cycles_and_tells_local_imports_apart(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "",
        "a/__init__.py": "",
        "a/x.py": "from iso_mj.b.y import thing\n",
        "b/__init__.py": "",
        "b/y.py": "thing = 1\ndef f():\n    from iso_mj.a import x\n    return x\n",
        "b/z.py": "from . import y\nimport iso_mj.a.x\n",
    })
    edges = ig.edges(root)
    by_pair = {(e.source, e.target): e.local for e in edges}
    assert by_pair == {("iso_mj.a.x", "iso_mj.b.y"): False, ("iso_mj.b.y", "iso_mj.a.x"): True,
                       ("iso_mj.b.z", "iso_mj.b.y"): False, ("iso_mj.b.z", "iso_mj.a.x"): False}
    assert ig.module_cycles(edges) == []  # the way back is function-local only
    assert ig.module_cycles(edges, include_local=True) == [["iso_mj.a.x", "iso_mj.b.y"]]
    assert ig.package_graph(edges) == {("iso_mj.a", "iso_mj.b"): False, ("iso_mj.b", "iso_mj.a"): False}
    assert ig.package_cycles(edges) == [["iso_mj.a", "iso_mj.b"]]


def test_the_command_prints_the_graph():
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "import_graph.py")], capture_output=True, text=True, check=True)
    assert "subpackage graph" in out.stdout and "iso_mj.experiment ->" in out.stdout
    assert "module cycles, module-level imports: none" in out.stdout
    assert "subpackage cycles, function-local imports included: none" in out.stdout
