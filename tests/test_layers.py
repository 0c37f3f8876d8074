"""The layer rules of docs/architecture.md, checked on the source: what each package may import.

Data flows one way, feed -> predict -> plan -> fly. The pure core (planning, prediction, data,
geodesy, the fence, energy, the config models) never touches the network, asyncio or MAVSDK, so it
is tested with plain data and reused unchanged by ``gcs plan``, dry runs and live flight. The
simulator speaks MAVLink through pymavlink only and shares just the models and geometry with the
service, so it can never lean on the code it is there to test.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CORE = ("gcs.plan", "gcs.predict", "gcs.data", "gcs.geo", "gcs.fence", "gcs.energy", "gcs.config", "gcs.errors")
IO_LIBS = ("asyncio", "mavsdk", "pymavlink", "aiohttp", "socket")
SERVICE = ("gcs.feed", "gcs.fly", "gcs.ops", "gcs.commands", "gcs.bench", "gcs.ui", "gcs.cli", "sitl")

#: (package, what it must not import, why)
RULES: list[tuple[str, tuple[str, ...], str]] = [
    *((pkg, IO_LIBS + SERVICE, "the pure core has no I/O and no service code") for pkg in CORE),
    ("gcs.plan", ("gcs.predict",), "planning takes predicted positions as arrays, not predictors"),
    ("gcs.predict", ("gcs.plan",), "prediction knows nothing of placement"),
    (
        "gcs.feed",
        ("mavsdk", "pymavlink", "gcs.fly", "gcs.ops", "gcs.commands", "gcs.ui", "sitl"),
        "feeds only produce fixes",
    ),
    ("gcs.fly", ("gcs.commands", "gcs.bench", "gcs.cli"), "the flight layer is called by commands, never the reverse"),
    ("gcs.ui", ("mavsdk", "pymavlink", "gcs.commands", "gcs.ops", "sitl"), "the operator view is read-only"),
    (
        "sitl",
        ("mavsdk", "gcs.fly", "gcs.feed", "gcs.plan", "gcs.predict", "gcs.ops", "gcs.commands"),
        "the simulator is independent of the service it tests",
    ),
]
#: Deliberate exceptions, each with its reason.
ALLOWED = {
    ("gcs.fly.demo", "sitl"): "gcs demo starts the built-in simulator in-process",
    ("gcs.config", "gcs.fly"): "a vehicle's autopilot is checked against the dialect registry (gcs.fly.dialect)",
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Absolute names of every module the file imports (relative imports resolved)."""
    mod = module_name(path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.add(name)
            out.update(f"{name}.{a.name}" for a in node.names)
    return out


def under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


SOURCES = sorted(p for d in ("gcs", "sitl") for p in (ROOT / d).rglob("*.py"))


def test_sources_found() -> None:
    assert len(SOURCES) > 50 and any(module_name(p) == "gcs.plan.period" for p in SOURCES)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: module_name(p))
def test_layer_rules(path: Path) -> None:
    mod = module_name(path)
    broken = []
    for pkg, forbidden, why in RULES:
        if not under(mod, pkg):
            continue
        for name in sorted(imports_of(path)):
            hit = next((f for f in forbidden if under(name, f)), None)
            if hit and (mod, hit) not in ALLOWED:
                broken.append(f"{mod} imports {name}: {why}")
    assert not broken, "\n".join(broken)


def test_relative_imports_resolve() -> None:
    # the checker itself: a relative import inside gcs.fly resolves to the absolute name
    names = imports_of(ROOT / "gcs" / "fly" / "controller.py")
    assert "gcs.plan" in names or any(n.startswith("gcs.plan.") for n in names)
