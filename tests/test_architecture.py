"""The package's import direction: a lower layer never imports a higher one.

An AST walk over every module of ``invcal/`` (module-level and function-level
imports alike, relative and absolute), checked against the layer order that
``invcal/__init__.py`` and the README's "Architecture" section declare.
"""

import ast
from pathlib import Path

import pytest

import invcal

PACKAGE = Path(invcal.__file__).parent

#: Bottom to top. Each entry may import itself and the entries before it.
LAYERS = ("helpers", "model", "measure", "identify", "compensate", "evaluate", "study", "sweep", "cli")
#: The top-level helper modules: importable from anywhere, importing no other invcal module.
HELPERS = {"errors", "fileio", "provenance", "timing"}
#: The public API and the ``python -m invcal`` entry point sit above every layer.
SURFACE = {"", "__main__"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer_of(module: str) -> str:
    head = module.split(".")[0]
    if module in SURFACE:
        return "surface"
    if head in HELPERS:
        return "helpers"
    if head in LAYERS:
        return head
    raise AssertionError(f"invcal.{module} belongs to no declared layer")


def imports(module: str, text: str, is_package: bool):
    """``(line, imported module under invcal, imported names)`` of every import in a module's source."""
    package = (module.split(".") if is_package else module.split(".")[:-1]) if module else []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                target = ".".join(base + ([node.module] if node.module else []))
            elif node.module and (node.module == "invcal" or node.module.startswith("invcal.")):
                target = node.module[len("invcal"):].lstrip(".")
            else:
                continue
            names = [a.name for a in node.names]
            if node.module is None or target == ".".join(package):  # "from . import x": x may be a module
                for name in names:
                    sub = f"{target}.{name}" if target else name
                    candidate = PACKAGE / Path(*sub.split("."))
                    if candidate.with_suffix(".py").exists() or (candidate / "__init__.py").exists():
                        yield node.lineno, sub, []
                    else:
                        yield node.lineno, target, [name]
            else:
                yield node.lineno, target, names
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("invcal."):
                    yield node.lineno, alias.name[len("invcal."):], []


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_has_a_layer_and_the_top_level_is_small():
    for path in MODULES:
        layer_of(module_name(path))
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= 8, top
    for layer in LAYERS[1:]:
        init = PACKAGE / layer / "__init__.py"
        assert init.exists() and ast.get_docstring(ast.parse(init.read_text())), f"{layer}/__init__.py needs a docstring"


def violations(module: str, text: str, is_package: bool = False):
    """Messages for every import of ``text`` (the source of ``invcal.<module>``) that breaks the rules."""
    mine = layer_of(module)
    found = []
    for line, target, names in imports(module, text, is_package):
        theirs = layer_of(target)
        where = f"invcal.{module}, line {line}: imports invcal.{target}"
        if mine != "surface":
            if theirs == "surface":
                found.append(f"{where}: only the API surface may import invcal itself")
            elif mine == "helpers" and theirs != "helpers":
                found.append(f"{where}: a helper imports no invcal layer")
            elif mine != "helpers" and theirs != "helpers" and LAYERS.index(theirs) > LAYERS.index(mine):
                found.append(f"{where}: layer {mine} imports the higher layer {theirs}")
        private = [n for n in names if n.startswith("_") and not n.startswith("__")]
        if private and target != module:
            found.append(f"{where}: private name(s) {', '.join(private)}")
    return found


@pytest.mark.parametrize("path", MODULES, ids=lambda p: module_name(p) or "__init__")
def test_no_module_imports_a_higher_layer_or_private_names(path):
    assert violations(module_name(path), path.read_text(), path.name == "__init__.py") == []


def test_the_checker_finds_planted_violations():
    """The checker itself: upward, helper-to-layer and private imports are each found; allowed ones are not."""
    assert violations("model.robot", "from ..study.pipeline import RIDGE\n")  # up, relative
    assert violations("measure.area", "def f():\n    from invcal.cli import main\n")  # up, absolute, in a function
    assert violations("fileio", "from .model.pose import pose_error\n")  # a helper reaching into a layer
    assert violations("measure.paths", "from ..model.puma560 import _solve_branches\n")  # private name
    assert violations("model.robot", "from .. import study\n")  # a package imported as a name
    assert violations("compensate.newton", "from ..model.pose import pose_error\nfrom ..fileio import rows_to_csv\n"
                      "from .base import Compensator\n") == []
