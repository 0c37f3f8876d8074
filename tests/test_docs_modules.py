"""docs/architecture.md's module map stays in step with the package.

Every ``gcs/...py`` path, ``gcs/.../`` folder and dotted ``gcs.xxx`` name the page writes exists, and
every module and package of ``gcs/`` (``__init__.py`` and private ``_*.py`` files aside) is named on it,
by path or by dotted name. Checked on the source (``ast``), nothing is imported.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"
PACKAGE = ROOT / "gcs"

#: ``gcs/fly/vehicle.py`` or ``gcs/feed/``; templates (``gcs/predict/<name>.py``, ``gcs/commands/*.py``) are
#: not paths and do not match
PATH = re.compile(r"(?<![\w/.-])gcs/(?:[A-Za-z_]\w*/)*(?:[A-Za-z_]\w*\.py\b|(?=[`\s),;]|$))")
#: ``gcs.fly.dialect`` or ``gcs.predict.protocol.Predictor``
DOTTED = re.compile(r"(?<![\w./-])gcs(?:\.[A-Za-z_]\w*)+")


def _text() -> str:
    return DOC.read_text(encoding="utf-8")


def module_files() -> list[Path]:
    """Every public module file of the package (no ``__init__.py``, no private ``_*.py``)."""
    return sorted(p for p in PACKAGE.rglob("*.py") if not p.name.startswith("_"))


def package_dirs() -> list[Path]:
    """Every folder of the package that holds Python modules (``gcs/fly/`` has no ``__init__.py``)."""
    return sorted({p.parent for p in PACKAGE.rglob("*.py")} - {PACKAGE})


def dotted_of(path: Path) -> str:
    """``gcs/fly/vehicle.py`` -> ``gcs.fly.vehicle``; a folder ``gcs/fly`` -> ``gcs.fly``."""
    parts = list(path.relative_to(ROOT).parts)
    if path.suffix == ".py":
        parts[-1] = path.stem
    return ".".join(parts)


def module_path(name: str) -> Path | None:
    """The file of module or package ``name`` (``gcs.fly`` -> its folder), or None if there is none."""
    base = ROOT.joinpath(*name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return base if base.is_dir() and any(base.glob("*.py")) else None


def top_level_names(path: Path) -> set[str]:
    """Names a module defines or imports at its top level (a folder without ``__init__.py``: its modules)."""
    if path.is_dir():
        return {p.stem for p in path.glob("*.py")} | {p.name for p in path.iterdir() if p.is_dir()}
    names: set[str] = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(t.id for t in targets if isinstance(t, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    if path.name == "__init__.py":  # a package's submodules are attributes too
        names |= {p.stem for p in path.parent.glob("*.py")} | {p.name for p in path.parent.iterdir() if p.is_dir()}
    return names


def resolve(name: str) -> tuple[str, bool]:
    """(the longest module prefix of ``name``, whether the rest names something that module defines)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        mod = ".".join(parts[:n])
        path = module_path(mod)
        if path is not None:
            return mod, n == len(parts) or parts[n] in top_level_names(path)
    return "", False


def written_paths() -> set[str]:
    return {m.group(0) for m in PATH.finditer(_text())}


def written_dotted() -> set[str]:
    return {m.group(0) for m in DOTTED.finditer(_text())}


def mentioned_modules() -> set[str]:
    """Dotted names of every module or package the page names, by path or by dotted name."""
    out: set[str] = set()
    for p in written_paths():
        out.add(p.removesuffix(".py").strip("/").replace("/", "."))
    for name in written_dotted():
        mod, _ = resolve(name)
        if mod:
            out.add(mod)
    return out


def test_the_checker_sees_paths_and_names() -> None:
    assert {"gcs/fly/controller.py", "gcs/plan/", "gcs/cli.py"} <= written_paths()
    assert {"gcs.plan", "gcs.fly.demo"} <= written_dotted()
    assert not any("<" in p or "*" in p for p in written_paths())  # templates are not paths
    assert resolve("gcs.predict.protocol.Predictor") == ("gcs.predict.protocol", True)
    assert resolve("gcs.fly.dialect.dialects") == ("gcs.fly.dialect", True)
    assert resolve("gcs.plan.nonexistent")[1] is False
    assert module_path("gcs.fly") is not None  # a folder of modules without __init__.py
    assert len(module_files()) > 50


def test_every_path_written_exists() -> None:
    missing = sorted(p for p in written_paths() if not (ROOT / p).exists())
    assert not missing, f"docs/architecture.md names paths that do not exist: {missing}"


def test_every_dotted_name_written_exists() -> None:
    missing = sorted(name for name in written_dotted() if not resolve(name)[1])
    assert not missing, f"docs/architecture.md names modules or attributes that do not exist: {missing}"


def test_every_module_is_in_the_map() -> None:
    mentioned = mentioned_modules()
    absent = [dotted_of(p) for p in module_files() if dotted_of(p) not in mentioned]
    assert not absent, (
        "modules of gcs/ that docs/architecture.md does not name (add each to the module map, "
        f"by path or dotted name, with its one job): {absent}"
    )


def test_every_package_is_in_the_map() -> None:
    mentioned = mentioned_modules()
    absent = [dotted_of(d) for d in package_dirs() if dotted_of(d) not in mentioned]
    assert not absent, f"packages of gcs/ that docs/architecture.md does not name: {absent}"
