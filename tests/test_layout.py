"""The package layers: physim.physics < physim (the task) < agents (its shared modules) <
the agent families agents.dqn, agents.mouse, agents.planning < agents.curiosity (a family
built on agents.dqn's learner) < experiments.

Each layer may import the ones below it and never one above: the engine imports nothing of
the task, physim nothing of agents, agents' shared modules no family, a family no other
family, agents nothing of experiments. Every ``import`` and ``from ... import`` statement
counts, also those inside functions, and so do ``importlib.import_module("...")`` calls with
a literal name.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

# (the layer a file belongs to, its folder relative to the repo root, its rank); the first
# match wins. Layers of one rank are peers: neither imports the other.
LAYERS = [("physim.physics", "physim/physics", 0), ("physim", "physim", 1),
          ("agents.dqn", "agents/dqn", 3), ("agents.mouse", "agents/mouse", 3),
          ("agents.planning", "agents/planning", 3), ("agents.curiosity", "agents/curiosity", 4),
          ("agents", "agents", 2), ("experiments", "experiments", 5)]
ORDER = [name for name, _, _ in LAYERS]
RANK = {name: rank for name, _, rank in LAYERS}


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer_of(module: str):
    """The layer a dotted module name belongs to, or None for anything outside the project."""
    for name in ORDER:  # deeper layers first
        if module == name or module.startswith(name + "."):
            return name
    return None


def imported_modules(source: str, module: str, is_package: bool):
    """(line, dotted name) of every module that ``source`` (the module ``module``) imports."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            if node.module is None or prefix in ORDER:
                # "from physim import observer" imports physim.observer
                for alias in node.names:
                    yield node.lineno, f"{prefix}.{alias.name}"
            else:
                yield node.lineno, prefix
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name) and node.func.id == "import_module"))):
            yield node.lineno, node.args[0].value


def violations(root: Path):
    """'path:line: layer imports module (layer above)' for every import against the layering."""
    found = []
    for layer, folder, mine in LAYERS:
        for path in sorted((root / folder).rglob("*.py")):
            module = _module_name(root, path)
            if layer_of(module) != layer:
                continue  # a file of a deeper layer, checked under its own
            for line, name in imported_modules(path.read_text(), module,
                                               path.name == "__init__.py"):
                theirs = layer_of(name)
                if name == "physim" and layer == "physim.physics":
                    theirs = "physim"  # the bare package runs physim/__init__: the task's layer
                if theirs is None:
                    continue
                if RANK[theirs] > mine:
                    found.append(f"{path.relative_to(root)}:{line}: {layer} imports {name} "
                                 f"(layer {theirs}, above it)")
                elif RANK[theirs] == mine and theirs != layer:
                    found.append(f"{path.relative_to(root)}:{line}: {layer} imports {name} "
                                 f"(layer {theirs}, a peer)")
    return found


def test_layers_import_only_downwards():
    found = violations(REPO_ROOT)
    assert not found, "imports against the layering:\n" + "\n".join(found)


def test_every_package_states_its_rule():
    for name in ORDER:
        init = REPO_ROOT / name.replace(".", "/") / "__init__.py"
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc, f"{init} has no docstring"
        assert 3 <= len(doc.splitlines()) <= 5, f"{init}: docstring of 3-5 lines"
        assert "import" in doc, f"{init}: the docstring says what the package may import"


@pytest.mark.parametrize("layer_file, line, allowed", [
    ("physim/physics/forces.py", "from physim.observer import TARGETS", False),
    ("physim/physics/forces.py", "from physim import actions", False),
    ("physim/physics/forces.py", "import physim", False),
    ("physim/physics/forces.py", "from . import state", True),
    ("physim/physics/forces.py", "from .. import env", False),
    ("physim/physics/forces.py", "from physim.physics import state", True),
    ("physim/env.py", "def f():\n    import agents.dqn.learner", False),
    ("physim/env.py", "from physim.physics.config import WorldConfig", True),
    ("physim/env.py", "import importlib\nimportlib.import_module('experiments.train')", False),
    ("agents/dqn/learner.py", "from experiments import runs", False),
    ("agents/dqn/learner.py", "from physim.observer import TARGETS", True),
    ("agents/dqn/training.py", "from agents.planning import search", False),
    ("agents/dqn/training.py", "from agents import sharding", True),
    ("agents/mouse/ppo.py", "from agents.dqn.config import make_env", False),
    ("agents/planning/planner.py", "from agents.evaluation import Policy", True),
    ("agents/evaluation.py", "from agents.dqn import exploration", False),
    ("agents/evaluation.py", "from agents.sharding import Layout", True),
    ("experiments/evaluate.py", "from agents.mouse import ppo", True),
    ("experiments/train.py", "from agents.dqn.learner import QTrainState", True),
])
def test_checker_catches_a_forbidden_import(tmp_path, layer_file, line, allowed):
    for _, folder, _ in LAYERS:
        (tmp_path / folder).mkdir(parents=True, exist_ok=True)
        (tmp_path / folder / "__init__.py").write_text('"""x"""\n')
    (tmp_path / layer_file).write_text(line + "\n")
    found = violations(tmp_path)
    assert (not found) == allowed, found


def test_nothing_points_outside_the_repository():
    """The repository stands alone: no tracked text file reads a path beside or above it (the
    specification's folder, a sibling checkout)."""
    import re
    import subprocess
    files = subprocess.run(["git", "ls-files"], cwd=REPO_ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    outside = re.compile(r"\.\./shared|parents?\[\d\]\s*/\s*['\"]shared['\"]|"
                         r"\.parent\s*/\s*['\"]shared['\"]")
    found = []
    for name in files:
        path = REPO_ROOT / name
        if path.suffix not in (".py", ".md", ".js", ".html", ".toml", ".cfg", ".sh", ".json",
                               ".yml", ".yaml", ".txt") and name not in ("Makefile", ".ci/run"):
            continue
        if name == "tests/test_layout.py":
            continue
        text = path.read_text(errors="replace")
        found += [f"{name}: {m.group(0)}" for m in outside.finditer(text)]
    assert not found, "paths outside the repository:\n" + "\n".join(found)
