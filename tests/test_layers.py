"""valveid's stages import only from stages to their left (README "Layout").

Every module's imports are read with :mod:`ast` (module level, inside functions and under
``TYPE_CHECKING`` alike: each is a dependency) and each imported valveid module must sit in
the importer's layer or one to its left:

    base -> io -> config -> kinematics -> dynamics -> identification -> reporting
         -> pipeline -> scaleout -> cli

The check itself is tested on a planted backward import, so an empty list of offences means
something.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: Layers from left to right: module-name prefixes (the longest matching prefix decides).
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "base",
        (
            "valveid",  # the package: a lazy name table, imports nothing at import time
            "valveid.errors",
            "valveid.defaults",
            "valveid.seeding",
            "valveid.parameters",
            "valveid.datasets",  # the bundled data files, read with importlib.resources
        ),
    ),
    ("io", ("valveid.io",)),
    ("config", ("valveid.config",)),  # reads the valve-train file with io.toml_file
    ("kinematics", ("valveid.kinematics",)),
    ("dynamics", ("valveid.dynamics", "valveid.valvetrain")),
    ("identification", ("valveid.identification",)),
    ("reporting", ("valveid.reporting",)),
    ("pipeline", ("valveid.pipeline",)),
    ("scaleout", ("valveid.scaleout",)),
    ("cli", ("valveid.cli", "valveid.cli_identify", "valveid.cli_util", "valveid.__main__")),
)
RANK = {prefix: i for i, (_, prefixes) in enumerate(LAYERS) for prefix in prefixes}


def layer(module: str) -> int:
    """Rank of a valveid module: its longest prefix in :data:`LAYERS`."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        if prefix in RANK:
            return RANK[prefix]
    raise KeyError(f"{module} is in no layer; add it to LAYERS")


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path, root: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every valveid module that ``path`` imports."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            for alias in node.names:
                candidate = f"{source}.{alias.name}"  # ``from pkg import submodule``
                is_module = (root / Path(*candidate.split("."))).with_suffix(".py").is_file() or (
                    root / Path(*candidate.split(".")) / "__init__.py"
                ).is_file()
                found.append((node.lineno, candidate if is_module else source))
    return [(line, m) for line, m in found if m == "valveid" or m.startswith("valveid.")]


def backward_imports(root: Path) -> list[str]:
    """Every import of a module to the right of the importer's layer, as text."""
    offences = []
    for path in sorted((root / "valveid").rglob("*.py")):
        importer = module_name(path, root)
        for line, imported in imported_modules(path, root):
            if layer(imported) > layer(importer):
                offences.append(
                    f"{path.relative_to(root)}:{line}: {importer} "
                    f"({LAYERS[layer(importer)][0]}) imports {imported} "
                    f"({LAYERS[layer(imported)][0]})"
                )
    return offences


def test_every_module_imports_only_from_its_left():
    assert backward_imports(SRC) == []


def test_every_module_is_in_a_layer():
    for path in (SRC / "valveid").rglob("*.py"):
        layer(module_name(path, SRC))


@pytest.mark.parametrize(
    ("importer", "statement", "backward"),
    [
        ("identification/x.py", "from valveid.reporting import figures", True),
        ("identification/x.py", "from ..pipeline import steps", True),
        ("dynamics/x.py", "import valveid.valvetrain", False),
        ("io/x.py", "from valveid import config", True),
        ("reporting/x.py", "from valveid.identification.report_data import ReportData", False),
        ("scaleout/x.py", "def f():\n    from valveid.cli import main", True),
    ],
)
def test_the_check_finds_a_planted_backward_import(tmp_path, importer, statement, backward):
    for module in ("reporting/figures", "pipeline/steps", "valvetrain", "config", "cli"):
        target = tmp_path / "valveid" / f"{module}.py"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text("")
    planted = tmp_path / "valveid" / importer
    planted.parent.mkdir(parents=True, exist_ok=True)
    planted.write_text(statement + "\n")
    offences = backward_imports(tmp_path)
    assert bool(offences) == backward, offences


@pytest.mark.parametrize("package", ["valveid", "valveid.identification"])
def test_every_lazy_public_name_resolves(package):
    import importlib

    module = importlib.import_module(package)
    for name in module.__all__:
        assert getattr(module, name) is not None, f"{package}.{name}"
