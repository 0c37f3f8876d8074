"""Model files (round trip, bad files), the predictor factory, and the ``gcs predict`` commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from gcs.errors import InputError
from gcs.predict.baselines import ConstantVelocity, KalmanCV, LastPosition
from gcs.predict.esn import EchoStateNetwork
from gcs.predict.model_io import load_model, load_predictor, save_model


def _data(n: int = 30) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    path = np.cumsum(rng.standard_normal((n, 60, 2)) + [2.0, 0.0], axis=1)
    path -= path[:, 39:40]
    return path[:, :40], path[:, 40:]


@pytest.mark.parametrize("mode", ["direct", "autoregressive"])
def test_esn_round_trip(tmp_path: Path, mode: str) -> None:
    X, Y = _data()
    m = EchoStateNetwork(n_reservoir=20, mode=mode, washout=5).fit(X, Y)
    p = tmp_path / "m.npz"
    save_model(m, p, {"train_users": ["a"]})
    back, meta = load_model(p)
    assert meta["train_users"] == ["a"] and back.get_params() == m.get_params()
    assert np.array_equal(back.predict(X), m.predict(X))
    assert np.array_equal(load_predictor(f"esn:{p}").predict(X), m.predict(X))


def test_baseline_round_trip_and_specs(tmp_path: Path) -> None:
    p = tmp_path / "k.npz"
    save_model(KalmanCV(20, q_over_r=1e-2), p)
    assert load_model(p)[0].q_over_r == 1e-2
    assert isinstance(load_predictor("cv"), ConstantVelocity) and load_predictor("cv:5").window_steps == 5
    assert isinstance(load_predictor("last"), LastPosition) and isinstance(load_predictor(str(p)), KalmanCV)
    shipped = load_predictor("esn")  # the packaged synthetic model loads and predicts the documented shape
    assert isinstance(shipped, EchoStateNetwork) and shipped.predict(np.zeros((2, 300, 2))).shape == (2, 100, 2)
    for bad in ("lstm", "cv:x", "kalman:3", str(p) + ".missing.npz"):
        with pytest.raises(InputError):
            load_predictor(bad)


def test_bad_model_files(tmp_path: Path) -> None:
    X, Y = _data()
    m = EchoStateNetwork(n_reservoir=20).fit(X, Y)
    good = tmp_path / "good.npz"
    save_model(m, good)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(InputError, match="not a model file"):
        load_model(junk)
    with pytest.raises(InputError, match="no such model file"):
        load_model(tmp_path / "missing.npz")
    other = tmp_path / "other.npz"
    np.savez(other, weights=np.zeros(3))
    with pytest.raises(InputError, match="missing 'kind'"):
        load_model(other)
    with np.load(good) as z:
        parts = {k: z[k] for k in z.files}
    wrong_shape = dict(parts, a_W_out=np.zeros((5, 5)))
    np.savez(tmp_path / "shape.npz", **wrong_shape)
    with pytest.raises(InputError, match="W_out has shape"):
        load_model(tmp_path / "shape.npz")
    np.savez(tmp_path / "kind.npz", **dict(parts, kind=np.array("transformer")))
    with pytest.raises(InputError, match="unknown model kind"):
        load_model(tmp_path / "kind.npz")
    np.savez(tmp_path / "missing.npz", **{k: v for k, v in parts.items() if k != "a_W_in"})
    with pytest.raises(InputError, match="missing array"):
        load_model(tmp_path / "missing.npz")
    save_model(ConstantVelocity(), tmp_path / "cv.npz")
    with pytest.raises(InputError, match="expected 'esn'"):
        load_predictor(f"esn:{tmp_path / 'cv.npz'}")


def test_cli_train_eval_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "esn.npz"
    data = "synthetic:8:0.5:3"
    assert (
        main(["predict", "train", "--data", data, "--reservoir", "20", "--stride", "40", "--out", str(model), "--json"])
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert (
        out["model"] == "esn" and len(out["test_users"]) == 2 and not set(out["test_users"]) & set(out["train_users"])
    )
    assert main(["predict", "eval", "--model", str(model), "--data", data, "--stride", "40", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res["models"]) == {"last", "cv", "cv30", "kalman", "esn", "ridge"}  # ridge: the reservoir ablation
    assert res["users"] == sorted(out["test_users"])  # held-out users by default
    for m in res["models"].values():
        assert {"ade_m", "fde_m", "rmse_deg", "rmse_m", "by_horizon", "by_speed"} <= set(m)
    assert (
        main(["predict", "plot", "--model", str(model), "--data", data, "--stride", "40", "--out-dir", str(tmp_path)])
        == 0
    )
    assert (tmp_path / "lonlat.png").stat().st_size > 1000 and (tmp_path / "track.png").is_file()


def test_cli_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_text("hello")
    assert main(["predict", "eval", "--model", str(bad), "--data", "synthetic:4:0.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "not a model file" in err[-1]
    assert main(["predict", "train", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "x.npz")]) == 2
    assert "no such file or directory" in capsys.readouterr().err
    empty = tmp_path / "geo"
    (empty / "Data" / "000" / "Trajectory").mkdir(parents=True)
    assert main(["predict", "train", "--data", str(empty), "--out", str(tmp_path / "x.npz")]) == 2
    assert "no usable trajectories" in capsys.readouterr().err


def test_cli_search_and_study(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gcs.predict.search import RIDGES

    data = ["--data", "synthetic:8:0.5:4", "--stride", "40"]
    assert main(["predict", "search", *data, "--trials", "2", "--reservoir", "15", "--folds", "2", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert len(res["trials"]) == 2 and res["best"]["ridge"] in RIDGES
    assert res["trials"][0]["ade_m"] <= res["trials"][1]["ade_m"]
    # the search never sees the held-out users of the default 75/25 split
    assert sorted(u for f in res["folds"] for u in f) and len(sorted(u for f in res["folds"] for u in f)) == 6
    assert main(["predict", "study", *data, "--sizes", "10,20", "--json"]) == 0
    study = json.loads(capsys.readouterr().out)
    assert set(study["esn"]) == {"10", "20"} and {"cv", "kalman"} <= set(study["baselines"])
    (tmp_path / "study.json").write_text(json.dumps(study))
    assert main(["predict", "plot", "--study", str(tmp_path / "study.json"), "--out-dir", str(tmp_path)]) == 0
    assert (tmp_path / "size_study.png").stat().st_size > 1000
    assert main(["predict", "study", *data, "--sizes", "ten"]) == 2
