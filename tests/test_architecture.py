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
HELPERS = {"errors", "fileio", "interrupts", "provenance", "timing"}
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


def _is_module(dotted: str) -> bool:
    candidate = PACKAGE / Path(*dotted.split(".")) if dotted else PACKAGE
    return candidate.with_suffix(".py").exists() or (candidate / "__init__.py").exists()


def imports(module: str, text: str, is_package: bool, bound=None):
    """``(line, imported module under invcal, imported names)`` of every import in a module's source.

    Also: ``importlib.import_module("invcal....")`` calls. ``bound``, if a dict, receives the local names
    that refer to invcal modules (``from ..model import puma560``, ``import invcal.x as p``).
    """
    bound = {} if bound is None else bound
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
            plain = []
            for alias in node.names:
                sub = f"{target}.{alias.name}" if target else alias.name
                if _is_module(sub):  # "from ..model import puma560": the name is a module
                    bound[alias.asname or alias.name] = sub
                    yield node.lineno, sub, []
                else:
                    plain.append(alias.name)
            if plain:
                yield node.lineno, target, plain
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "invcal" or alias.name.startswith("invcal."):
                    sub = alias.name[len("invcal"):].lstrip(".")
                    bound[alias.asname or "invcal"] = sub if alias.asname else ""
                    yield node.lineno, sub, []
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == \
                "import_module" and node.args and isinstance(node.args[0], ast.Constant) and \
                str(node.args[0].value).startswith("invcal"):
            yield node.lineno, str(node.args[0].value)[len("invcal"):].lstrip("."), []


def private_attributes(text: str, bound: dict):
    """``(line, module, name)`` of every ``alias._private`` where ``alias`` is bound to an invcal module."""
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            chain, value = [], node.value
            while isinstance(value, ast.Attribute):
                chain.insert(0, value.attr)
                value = value.value
            if isinstance(value, ast.Name) and value.id in bound:
                target = ".".join([p for p in [bound[value.id], *chain] if p])
                if _is_module(target):
                    yield node.lineno, target, node.attr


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
    bound = {}
    for line, target, names in list(imports(module, text, is_package, bound)):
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
    for line, target, name in private_attributes(text, bound):
        if target != module:
            found.append(f"invcal.{module}, line {line}: uses the private name {name} of invcal.{target}")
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
    assert violations("measure.paths", "from ..model import puma560\nx = puma560._solve_branches\n")
    assert violations("measure.paths", "import invcal.model.puma560 as p\nx = p._solve\n")
    assert violations("measure.paths", "import invcal\nx = invcal.model.puma560._solve\n")
    assert violations("model.robot", "import importlib\nimportlib.import_module('invcal.cli')\n")  # up, by name
    assert violations("compensate.newton", "from ..model.pose import pose_error\nfrom ..fileio import rows_to_csv\n"
                      "from .base import Compensator\n") == []
