"""The predictor registry: every ``PREDICTOR_KINDS`` declared by a module of :mod:`gcs.predict`.

Found once, on first use, by importing the package's modules (no list to keep
in sync): a new predictor is one module that declares its :class:`PredictorKind`.
Everything that names predictors reads this: :func:`gcs.predict.model_io.load_predictor`,
``gcs predict``'s ``--model`` choices and help, :func:`gcs.predict.evaluate.default_baselines`,
the controller (through ``load_predictor``) and the plots.
"""

from __future__ import annotations

import importlib
import pkgutil
from functools import lru_cache

from gcs.predict.protocol import Predictor, PredictorKind


@lru_cache(maxsize=1)
def kinds() -> dict[str, PredictorKind]:
    """All registered kinds by name, in module-name order."""
    import gcs.predict as package

    found: dict[str, PredictorKind] = {}
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.ispkg or info.name in ("registry", "protocol"):
            continue
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        for kind in getattr(module, "PREDICTOR_KINDS", ()):
            if kind.name in found:
                raise RuntimeError(f"predictor kind {kind.name!r} is declared twice (gcs.predict.{info.name})")
            found[kind.name] = kind
    return found


def get(name: str) -> PredictorKind | None:
    return kinds().get(name)


def names() -> list[str]:
    return list(kinds())


def spec_help() -> str:
    """``cv[:WINDOW], last, ...``: the spec forms, for help strings and error messages."""
    return ", ".join(k.spec_help for k in kinds().values())


def baselines(horizon_steps: int) -> dict[str, Predictor]:
    """Fresh instances of every kind's evaluation baselines."""
    return {name: make(horizon_steps) for k in kinds().values() for name, make in k.baselines.items()}


def plotted_baselines() -> list[str]:
    return [name for k in kinds().values() for name in k.plotted]


def styles() -> dict[str, dict[str, str]]:
    return {name: dict(style) for k in kinds().values() for name, style in k.styles.items()}


def ablations(model: Predictor) -> dict[str, Predictor]:
    """Unfitted ablations of a fitted model (kinds whose ``ablates`` names its kind), by kind name."""
    return {k.name: k.from_model(model) for k in kinds().values() if model.kind in k.ablates and k.from_model}
