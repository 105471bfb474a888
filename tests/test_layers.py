"""The package's layering (README, "Layers"): a module imports only its own
package and the layers below it, at module level or inside a function."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from riskpred.runtime import paths

PACKAGE = paths.REPO_ROOT / "riskpred"
# bottom to top; layers of one rank do not import each other
LAYERS = {"runtime": 0, "metrics": 1, "schema": 1, "data": 2, "model": 3, "risk": 3, "report": 4, "training": 5,
          "experiments": 6, "book": 7, "commands": 8, "cli": 9, "__main__": 10}


def layer_of(module: str) -> str:
    """``riskpred.report.study`` -> ``report``; ``riskpred.cli`` -> ``cli``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path, root: Path = PACKAGE) -> set[str]:
    """The ``riskpred`` modules (or packages) that ``path`` imports anywhere in its code."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.update([target] if node.module else [f"{target}.{alias.name}" for alias in node.names])
    return {name for name in found if name.split(".")[0] == "riskpred"}


def violations(package: Path = PACKAGE) -> list[str]:
    """``module -> imported module`` for every import of a layer that is not below the importer's."""
    lines = []
    for path in sorted(package.rglob("*.py")):
        source = module_name(path, package)
        mine = layer_of(source)
        if source == "riskpred":  # the package's face: a docstring and its version
            continue
        if mine not in LAYERS:
            lines.append(f"{source}: in no layer; expected one of {sorted(LAYERS)}")
            continue
        for target in sorted(imported_modules(path, package)):
            theirs = layer_of(target)
            if theirs and theirs != mine and (theirs not in LAYERS or LAYERS[theirs] >= LAYERS[mine]):
                lines.append(f"{source} -> {target}")
    return lines


def test_every_import_goes_down_the_layers():
    assert violations() == []


def test_report_reads_only_data_risk_model_names_and_the_schema():
    allowed = {"report", "data", "risk", "schema", "runtime"}
    bad = [f"{module_name(p)} -> {t}" for p in sorted((PACKAGE / "report").rglob("*.py"))
           for t in sorted(imported_modules(p))
           if layer_of(t) not in allowed and not (layer_of(t) == "model" and t.startswith("riskpred.model.names"))]
    assert bad == []


@pytest.mark.parametrize("source, line", [
    ("from riskpred.training.loop import train\n", "riskpred.report.bad -> riskpred.training.loop"),
    ("def f():\n    from riskpred.experiments import study\n", "riskpred.report.bad -> riskpred.experiments"),
    ("from ..commands import train\n", "riskpred.report.bad -> riskpred.commands"),
])
def test_an_import_up_the_layers_is_found(tmp_path, source, line):
    report = tmp_path / "riskpred" / "report"
    report.mkdir(parents=True)
    (report / "bad.py").write_text(source)
    assert violations(tmp_path / "riskpred") == [line]
