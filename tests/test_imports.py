"""The package's import graph: no cycles, imports only downwards through the layers, no
``_private`` names taken from another module, and imports at the top of each file (except the
optional dependencies listed below)."""

from __future__ import annotations

import argparse
import ast
import subprocess
import sys
from pathlib import Path

import pytest

from mjx_mouse import cli

PACKAGE = Path(__file__).resolve().parents[1] / "mjx_mouse"

# Layer of each subpackage or top-level module (docs/architecture.md); a module may import
# modules of its own layer or below. Anything not listed is a command (the top layer).
LAYERS = {"mjx_mouse.paths": 0, "mjx_mouse.core": 1, "mjx_mouse.config": 2,
          "mjx_mouse.analysis": 3, "mjx_mouse.engine": 4, "mjx_mouse.tuning": 4}
COMMAND_LAYER = 5
# Imported inside a function on purpose: optional extras, or heavy packages only one command uses.
# evosax: CMA-ES of `mjx-mouse tune` only; it imports flax, seconds that no other command needs.
OPTIONAL = {"warp", "submitit", "imageio", "mujoco.viewer", "matplotlib", "nbformat", "evosax"}


def modules() -> dict[str, Path]:
  out = {}
  for p in sorted(PACKAGE.rglob("*.py")):
    parts = p.relative_to(PACKAGE.parent).with_suffix("").parts
    name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
    out[name] = p
  return out


MODULES = modules()


def layer(name: str) -> int:
  best = max((k for k in LAYERS if name == k or name.startswith(k + ".")), key=len, default=None)
  return LAYERS[best] if best else COMMAND_LAYER


def imports(path: Path):
  """(imported module, names taken from it, top level?) of every import of mjx_mouse modules
  and every import of anything, with whether it sits at the top of the file."""
  tree = ast.parse(path.read_text())
  top = set(map(id, tree.body))
  for node in ast.walk(tree):
    if isinstance(node, ast.Import):
      for a in node.names:
        yield a.name, [], id(node) in top, a.asname
    elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
      yield node.module, [(a.name, a.asname) for a in node.names], id(node) in top, None


def graph() -> dict[str, set[str]]:
  edges = {}
  for name, path in MODULES.items():
    deps = set()
    for mod, names, _, _ in imports(path):
      if not mod.startswith("mjx_mouse"):
        continue
      for n, _ in names:
        deps.add(f"{mod}.{n}" if f"{mod}.{n}" in MODULES else mod)
      if not names:
        deps.add(mod)
    edges[name] = {d for d in deps if d in MODULES and d != name}
  return edges


def test_no_import_cycles():
  edges = graph()
  index, low, stack, on, cycles = {}, {}, [], set(), []

  def visit(v):
    index[v] = low[v] = len(index)
    stack.append(v)
    on.add(v)
    for w in edges[v]:
      if w not in index:
        visit(w)
        low[v] = min(low[v], low[w])
      elif w in on:
        low[v] = min(low[v], index[w])
    if low[v] == index[v]:
      comp = []
      while True:
        w = stack.pop()
        on.discard(w)
        comp.append(w)
        if w == v:
          break
      if len(comp) > 1:
        cycles.append(sorted(comp))

  for v in edges:
    if v not in index:
      visit(v)
  assert cycles == []


def test_imports_go_down_the_layers():
  up = [(a, b) for a, deps in graph().items() for b in deps
        if layer(b) > layer(a) and not b == "mjx_mouse"]
  assert up == []


def test_no_private_names_from_other_modules():
  bad = []
  for name, path in MODULES.items():
    aliases = {}
    for mod, names, _, asname in imports(path):
      if not mod.startswith("mjx_mouse"):
        continue
      for n, a in names:
        full = f"{mod}.{n}"
        if full in MODULES:
          aliases[a or n] = full
        elif n.startswith("_"):
          bad.append(f"{name}: from {mod} import {n}")
      if not names:
        aliases[asname or mod] = mod
    for node in ast.walk(ast.parse(path.read_text())):
      if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
          and node.value.id in aliases and node.attr.startswith("_")
          and not node.attr.startswith("__")):
        bad.append(f"{name}: {aliases[node.value.id]}.{node.attr}")
  assert bad == []


def test_imports_at_the_top():
  inner = []
  for name, path in MODULES.items():
    for mod, _, top, _ in imports(path):
      if not top and mod.split(".")[0] not in OPTIONAL and mod not in OPTIONAL:
        inner.append(f"{name}: {mod}")
  assert inner == []


@pytest.mark.parametrize("folder", ["mjx_mouse", "models"])
def test_no_history_in_code_or_model_files(folder):
  import re
  root = PACKAGE.parent / folder
  pat = re.compile(r"\b(issue|session) \d+|\bissue\d+\b", re.IGNORECASE)
  hits = [f"{p.relative_to(root.parent)}:{i + 1}" for p in sorted(root.rglob("*"))
          if p.suffix in (".py", ".toml", ".xml")
          for i, line in enumerate(p.read_text().splitlines()) if pat.search(line)]
  assert hits == []


def test_the_entry_point_is_light():
  """``mjx_mouse.cli`` parses without JAX, MuJoCo, NumPy or the analysis stack (they load with
  the command's module in mjx_mouse.app), so that --help and a mistyped option answer at once."""
  code = ("import sys, mjx_mouse.cli as c; c.build_parser(); print(sorted(m for m in ('jax', "
          "'mujoco', 'numpy', 'scipy', 'xarray', 'matplotlib') if m in sys.modules))")
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
  assert r.stdout.strip() == "[]"


def test_one_app_module_per_command():
  parser = cli.build_parser()
  sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
  assert set(sub.choices) == {p.stem for p in (PACKAGE / "app").glob("*.py")} - {"__init__"}
