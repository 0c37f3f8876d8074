"""The Predictor protocol and registry: every registered kind honours the contract, a new kind is one module,
and model files that would exhaust memory or hold NaN weights are refused with one line."""

from __future__ import annotations

import json
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

import gcs.predict
from gcs.cli import main
from gcs.errors import InputError
from gcs.predict import model_io, registry
from gcs.predict.evaluate import default_baselines
from gcs.predict.model_io import load_model, load_predictor, save_model
from gcs.predict.protocol import Predictor, StatefulPredictor


def _walks(n: int = 12, hist: int = 40, fut: int = 15) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.normal(0.0, 0.5, (n, hist + fut, 2)) + [1.5, 0.5], axis=1)
    path -= path[:, hist - 1 : hist]
    return path[:, :hist], path[:, hist:]


def test_registry_holds_the_known_kinds_and_each_honours_the_protocol(tmp_path: Path) -> None:
    assert {"esn", "cv", "last", "kalman"} <= set(registry.names())
    X, Y = _walks()
    for name, kind in registry.kinds().items():
        try:
            model = kind.from_spec("", Y.shape[1])
        except ValueError:  # a kind that needs a model file (ridge:PATH.npz)
            model = None
        if model is not None:
            assert isinstance(model, Predictor), name
            if name != "esn":  # a baseline spec follows the asked horizon; the shipped ESN keeps its own (100)
                assert model.output_steps() == Y.shape[1]
        fresh = kind.cls(**kind.train_params)
        fresh.set_params(**{k: v for k, v in fresh.get_params().items() if k == "horizon_steps"})
        fitted = fresh.fit(X, Y)
        p = fitted.predict(X)
        assert p.shape == (len(X), Y.shape[1], 2) and np.all(np.isfinite(p)), name
        save_model(fitted, tmp_path / f"{name}.npz")
        back, _ = load_model(tmp_path / f"{name}.npz")
        assert back.kind == name and np.allclose(back.predict(X), p), name
    assert isinstance(load_predictor("esn"), StatefulPredictor)
    assert not isinstance(load_predictor("cv"), StatefulPredictor)
    assert {"last", "cv", "cv30", "kalman"} <= set(default_baselines(10))


def test_a_new_predictor_is_one_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    """Drop one module into the package path: the factory, the baselines and `gcs predict eval` see it."""
    (tmp_path / "halfway.py").write_text(
        textwrap.dedent(
            '''
            import numpy as np
            from gcs.predict.baselines import ConstantVelocity
            from gcs.predict.protocol import PredictorKind

            class HalfSpeed(ConstantVelocity):
                """Constant velocity at half the speed (undershoots on purpose)."""
                kind = "halfway"
                def predict(self, X, progress=False):
                    X = np.asarray(X, dtype=float)
                    return 0.5 * super().predict(X) + 0.5 * X[:, -1:, :]

            PREDICTOR_KINDS = (
                PredictorKind("halfway", HalfSpeed, "half-speed extrapolation", "halfway",
                              lambda arg, h: HalfSpeed(h), baselines={"halfway": HalfSpeed}),
            )
            '''
        )
    )
    monkeypatch.setattr(gcs.predict, "__path__", [*gcs.predict.__path__, str(tmp_path)])
    registry.kinds.cache_clear()
    try:
        m = load_predictor("halfway", 4)
        X = np.arange(10.0)[None, :, None] * np.array([2.0, 0.0])
        assert np.allclose(m.predict(X - X[:, -1:])[0, :, 0], [1.0, 2.0, 3.0, 4.0])  # half of 2 m/step
        assert "halfway" in default_baselines(4)
        assert main(["predict", "eval", "--model", "halfway", "--data", "synthetic:4:0.5:1", "--json"]) == 0
        assert "halfway" in json.loads(capsys.readouterr().out)["models"]
    finally:
        registry.kinds.cache_clear()
        sys.modules.pop("gcs.predict.halfway", None)


def test_baseline_spec_follows_horizon(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`--horizon 10` with a baseline spec used to predict 100 steps against 10-step targets and crash."""
    rows = ["ue_id,t,lat,lon"] + [
        f"u{u},{1_700_000_000 + 3 * k},{39.9 + 1e-5 * k * (u + 1)},{116.4 + 2e-5 * k}"
        for u in range(3)
        for k in range(60)
    ]
    csv = tmp_path / "T.csv"
    csv.write_text("\n".join(rows) + "\n")
    args = ["predict", "eval", "--model", "cv", "--data", str(csv), "--history", "20", "--horizon", "10"]
    assert main([*args, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["windows"] > 0 and set(res["models"]) >= {"cv", "cv30", "kalman", "last"}
    assert res["models"]["cv"]["ade_m"] < 1.0  # straight lines at constant speed: constant velocity is exact


def test_nan_weights_are_refused(tmp_path: Path) -> None:
    X, Y = _walks()
    from gcs.predict.esn import EchoStateNetwork

    m = EchoStateNetwork(n_reservoir=15, dtype="float64").fit(X, Y)
    m.W_out_[0, 3, 1] = np.nan
    save_model(m, tmp_path / "nan.npz")
    with pytest.raises(InputError, match=r"nan\.npz: array 'W_out' holds 1 NaN"):
        load_model(tmp_path / "nan.npz")


def test_a_file_that_inflates_past_the_limit_is_refused_before_loading(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Sizes come from the zip headers: nothing is inflated. (Limit lowered so the bomb stays small to build.)"""
    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open("a_W_out.npy", "w") as f:
            np.lib.format.write_array(f, np.zeros(4 * 2**20 // 8))  # 4 MiB of zeros -> ~4 kB compressed
    assert bomb.stat().st_size < 64_000
    monkeypatch.setattr(model_io, "MAX_UNCOMPRESSED_BYTES", 2**20)
    loaded: list[object] = []
    monkeypatch.setattr(np, "load", lambda *a, **k: loaded.append(a))
    with pytest.raises(InputError, match=r"bomb\.npz: members decompress to 4 MiB, more than the 1 MiB"):
        load_model(bomb)
    assert not loaded


def test_the_reservoir_ablation_is_the_esn_readout_without_reservoir(tmp_path: Path) -> None:
    """Exact on straight lines of any speed and heading (normalised inputs, residual over extrapolation),
    the same predictions streamed as in batch, and built from a fitted ESN's own settings."""
    from gcs.predict.esn import EchoStateNetwork
    from gcs.predict.ridge import DelayLineReadout
    from gcs.predict.streaming import StreamingPredictor

    rng = np.random.default_rng(4)
    ang, spd = rng.uniform(-np.pi, np.pi, 20), rng.uniform(1.0, 40.0, 20)
    k = np.arange(-39, 11, dtype=float)
    path = (spd * 3.0)[:, None, None] * k[None, :, None] * np.stack([np.cos(ang), np.sin(ang)], -1)[:, None, :]
    X, Y = path[:, :40], path[:, 40:]
    m = DelayLineReadout(lags=5, ridge=1e-6).fit(X, Y)
    assert np.abs(m.predict(X) - Y).max() < 1e-6
    Xw, Yw = _walks(10)
    w = DelayLineReadout(lags=4, dtype="float64").fit(Xw, Yw)
    sp = StreamingPredictor(w)
    for t in range(Xw.shape[1]):
        sp.update([f"u{i}" for i in range(len(Xw))], Xw[:, t])
    assert np.allclose(sp.predict([f"u{i}" for i in range(len(Xw))]) - Xw[:, -1:], w.predict(Xw), atol=1e-9)
    esn = EchoStateNetwork(n_reservoir=10, ema_beta=0.1, ridge=0.5, speed_bins_mps=(2.0,)).fit(Xw, Yw)
    abl = registry.ablations(esn)["ridge"]
    assert isinstance(abl, DelayLineReadout) and abl.ema_beta == 0.1 and abl.ridge == 0.5
    assert abl.speed_bins_mps == (2.0,)
