"""``gcs bench predict``: the ESN against reservoirpy at equal N_x and equal data, and the streaming cost.

reservoirpy (the ``bench`` extra) is given *the same* reservoir (our ``W``, ``W_in``,
bias, leak) and the same normalised input sequences, and its ``Ridge`` the same
weighted design, so the two differ only in how they compute: the run also
reports how far apart their reservoir states and predictions are (a
cross-check of our equations against an independent implementation).
Streaming: advance N UEs one step and predict ``horizon`` steps for all of them.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.errors import InputError

if TYPE_CHECKING:
    from gcs.predict.esn import EchoStateNetwork


def _timed(fn, *a, **k) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn(*a, **k)
    return out, time.perf_counter() - t0


def _reservoirpy_side(m, Xtr, Ytr, Xte, Yte, workers: int) -> dict[str, Any]:
    """Train and predict with reservoirpy's Reservoir + Ridge on the ESN's own weights and inputs."""
    try:
        import reservoirpy
        from reservoirpy.nodes import Reservoir, Ridge
    except ImportError:
        return {"missing": "reservoirpy is not installed (pip install 'uavbs-gcs[bench]'); only our figures are shown"}
    try:
        reservoirpy.verbosity(0)
    except AttributeError:
        pass
    from gcs.predict.kinematics import cv_body, encode_sequence, frame, from_body, to_body

    def states(X):
        U, _, _, kin = encode_sequence(np.diff(X, axis=1), m.step_s, m.ema_beta, m.normalise)
        res = Reservoir(
            units=m.n_reservoir,
            lr=m._leak.astype(float),
            W=m.W_.astype(float),
            Win=m.W_in_,
            bias=m.b_,
            input_dim=U.shape[2],
        )
        out = res.run(U, workers=workers)  # (n, T, N_x): reservoirpy runs one series at a time
        return np.asarray(out)[:, -1, :], U[:, -1], kin

    t0 = time.perf_counter()
    x, u, kin = states(Xtr)
    S = frame(kin)[2][:, None]
    F = np.hstack([x, u, np.ones((x.shape[0], 1))]) * S
    T = (to_body(kin, Ytr) - cv_body(kin, Ytr.shape[1])).reshape(len(Xtr), -1) * S
    bins = m._bins(u[:, 2])
    readouts = {}
    for b in np.unique(bins):  # one reservoirpy Ridge per speed bin, like the ESN's readouts
        sel = bins == b
        readouts[int(b)] = Ridge(ridge=m.ridge_value() * float((S[sel] ** 2).sum()), fit_bias=False).fit(F[sel], T[sel])
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    xe, ue, kine = states(Xte)
    Fe = np.hstack([xe, ue, np.ones((xe.shape[0], 1))])
    be = m._bins(ue[:, 2])
    body = np.zeros((len(Xte), T.shape[1]))
    for b, r in readouts.items():
        sel = be == b
        if sel.any():
            body[sel] = r.run(Fe[sel])
    body = body.reshape(len(Xte), -1, 2) + cv_body(kine, Yte.shape[1])
    outside = m._outside(ue)
    body[outside] = cv_body(kine, Yte.shape[1])[outside]  # the same fallback gate
    pred = from_body(kine, body)
    predict_s = time.perf_counter() - t0
    return {"version": reservoirpy.__version__, "fit_s": fit_s, "predict_s": predict_s, "pred": pred, "states": xe}


def _fixes(n_ues: int, steps: int, seed: int) -> list[np.ndarray]:
    """``steps`` fixes (n_ues, 2) of a crowd drifting at random velocities with jitter, the same for every side."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-2000, 2000, (n_ues, 2))
    vel = rng.normal(0, 3.0, (n_ues, 2))
    out = []
    for _ in range(steps):
        xy = xy + vel + rng.normal(0, 1.0, xy.shape)
        out.append(xy)
    return out


def _stream(model, history_steps: int | None = None, use_columns: bool = True, readout_dtype: str = "float64"):
    """A :class:`StreamingPredictor`; ``readout_dtype`` for an ESN's column layout."""
    from gcs.predict.esn import ReservoirColumns
    from gcs.predict.streaming import StreamingPredictor

    sp = StreamingPredictor(model, history_steps=history_steps, use_columns=use_columns)
    if isinstance(sp.columns, ReservoirColumns):
        sp.columns.readout_dtype = readout_dtype
    return sp


def _streaming(model, fixes: list[np.ndarray], warm_steps: int, keep: int = -1, **stream_kw: Any) -> dict[str, Any]:
    """Time ``update`` (one fix for every UE) and ``predict`` (the whole horizon for every UE) after
    ``warm_steps`` fixes, once per remaining fix; the medians, and the forecast after fix ``keep``."""
    ids = [f"ue{i}" for i in range(fixes[0].shape[0])]
    sp = _stream(model, **stream_kw)
    for xy in fixes[:warm_steps]:
        sp.update(ids, xy)
    ups, preds, kept = [], [], None
    for k, xy in enumerate(fixes[warm_steps:], warm_steps):
        ups.append(_timed(sp.update, ids, xy)[1])
        pred, dt = _timed(sp.predict, ids)
        preds.append(dt)
        kept = pred if k == keep % len(fixes) else kept
    return {
        "n_ues": len(ids),
        "update_s": float(np.median(ups)),
        "predict_s": float(np.median(preds)),
        "total_s": float(np.median(np.add(ups, preds))),
        "repeats": len(ups),
        "pred": kept,
    }


def _streamed_ade(model, Xte: np.ndarray, Yte: np.ndarray, **stream_kw: Any) -> float:
    """ADE of the forecasts made by streaming each test window's history fix by fix (all windows at once)."""
    from gcs.predict.metrics import ade_m

    ids = [f"w{i}" for i in range(len(Xte))]
    sp = _stream(model, history_steps=Xte.shape[1], **stream_kw)
    for t in range(Xte.shape[1]):
        sp.update(ids, Xte[:, t])
    return ade_m(sp.predict(ids)[:, : Yte.shape[1]] - Xte[:, -1][:, None, :], Yte)


def _reservoirpy_streaming(m, fixes: list[np.ndarray], warm_steps: int) -> dict[str, Any]:
    """The same stream through reservoirpy: its ``Reservoir`` node (our reservoir, float64) stepped once per UE
    with that UE's state (its public API advances one state per node), and its ``Ridge`` node (our readout
    weights) on all UEs at once; our encoder, gate and rotation around them."""
    try:
        import reservoirpy
        from reservoirpy.nodes import Reservoir, Ridge
    except ImportError:
        return {"missing": "reservoirpy is not installed (pip install 'uavbs-gcs[bench]')"}
    from gcs.predict.kinematics import KinState, cv_body, encode, from_body

    n = fixes[0].shape[0]
    res = Reservoir(units=m.n_reservoir, lr=m._leak.astype(float), W=m.W_.astype(float), Win=m.W_in_, bias=m.b_)
    res.step(np.zeros(4))  # initialise the node (input dimension)
    outs = [Ridge(Wout=w, bias=np.zeros(w.shape[1])) for w in m.W_out_]
    X, u, kin, last = np.zeros((n, m.n_reservoir)), np.zeros((n, 4)), KinState.zeros(n, m.normalise), fixes[0]

    def update(xy: np.ndarray) -> None:
        nonlocal u, last
        u = encode(kin, xy - last, m.step_s, m.ema_beta)
        for i in range(n):
            res.state = {"out": X[i]}
            X[i] = res.step(u[i])
        last = xy

    def predict() -> np.ndarray:
        F = np.hstack([X, u, np.ones((n, 1))])
        bins = m._bins(u[:, 2])
        body = np.zeros((n, m.W_out_.shape[2]))
        for b, ro in enumerate(outs):
            sel = bins == b
            if sel.any():
                body[sel] = ro.run(F[sel])
        body = body.reshape(n, -1, 2)
        base = cv_body(kin, body.shape[1])
        body = np.where(m._outside(u)[:, None, None], 0.0, body) + base  # the default residual + gate
        return from_body(kin, body) + last[:, None, :]

    for xy in fixes[1:warm_steps]:
        update(xy)
    ups, preds = [], []
    for xy in fixes[warm_steps:]:
        ups.append(_timed(update, xy)[1])
        pred, dt = _timed(predict)
        preds.append(dt)
    return {
        "version": reservoirpy.__version__,
        "update_s": float(np.median(ups)),
        "predict_s": float(np.median(preds)),
        "total_s": float(np.median(np.add(ups, preds))),
        "repeats": len(ups),
        "pred": pred,
    }


def cmd_bench_predict(args: argparse.Namespace) -> int:
    from gcs.predict.baselines import ConstantVelocity
    from gcs.predict.esn import EchoStateNetwork
    from gcs.predict.metrics import ade_m

    if args.stream_repeats < 1:
        raise InputError(f"--stream-repeats: need at least 1, got {args.stream_repeats}")
    Xtr, Ytr, Xte, Yte = _bench_windows(args)
    out: dict[str, Any] = {
        "data": args.data,
        "n_reservoir": args.reservoir,
        "train_windows": int(len(Xtr)),
        "test_windows": int(len(Xte)),
    }
    for dtype in ("float32", "float64"):
        m = EchoStateNetwork(n_reservoir=args.reservoir, seed=args.seed, dtype=dtype)
        _, fit_s = _timed(m.fit, Xtr, Ytr)
        pred, pred_s = _timed(m.predict, Xte)
        out[f"ours_{dtype}"] = {"fit_s": fit_s, "predict_s": pred_s, "ade_m": ade_m(pred, Yte)}
        if dtype == "float64":
            m64, pred64 = m, pred
    out["cv"] = {"ade_m": ade_m(ConstantVelocity(Ytr.shape[1]).predict(Xte), Yte)}
    print("running reservoirpy on the same reservoir and data ...", file=sys.stderr)
    out["reservoirpy"] = _reservoirpy_row(m64, pred64, Xtr, Ytr, Xte, Yte, args.workers)
    print(f"streaming: {args.ues} UEs, N_x={args.stream_reservoir} ...", file=sys.stderr)
    out["streaming"] = _streaming_rows(args, Xtr, Ytr, Xte, Yte)
    if args.json:
        print(json.dumps(out))
        return 0
    _print_bench(args, out, Ytr.shape[1])
    return 0


def _streaming_rows(
    args: argparse.Namespace, Xtr: np.ndarray, Ytr: np.ndarray, Xte: np.ndarray, Yte: np.ndarray
) -> dict[str, Any]:
    """The streaming ESN (column layout), its row-by-row reference, reservoirpy and constant velocity, all on
    the same fixes: timings, how far each forecast is from ours, and the ADE of the streamed test windows."""
    import os

    from gcs.predict.baselines import ConstantVelocity
    from gcs.predict.esn import EchoStateNetwork

    sm = EchoStateNetwork(n_reservoir=args.stream_reservoir, seed=args.seed).fit(Xtr, Ytr)
    warm = 5
    fixes = _fixes(args.ues, warm + args.stream_repeats, args.seed)
    load0 = os.getloadavg()
    at = warm + min(2, args.stream_repeats - 1)  # the forecasts compared: after the third timed fix at most
    rows: dict[str, Any] = {"esn": _streaming(sm, fixes, warm, keep=at)}
    ours = rows["esn"].pop("pred")
    rows["esn"]["ade_m"] = _streamed_ade(sm, Xte, Yte)
    ref = _streaming(sm, fixes[: at + 1], warm, use_columns=False)
    ref["max_abs_diff_m"] = float(np.abs(ref.pop("pred") - ours).max())
    ref["ade_m"] = _streamed_ade(sm, Xte, Yte, use_columns=False)
    rows["esn_rows"] = ref
    f32 = _streaming(sm, fixes, warm, keep=at, readout_dtype="float32")
    f32["max_abs_diff_m"] = float(np.abs(f32.pop("pred") - ours).max())
    f32["ade_m"] = _streamed_ade(sm, Xte, Yte, readout_dtype="float32")
    rows["esn_f32"] = f32
    print("streaming the same fixes through reservoirpy, one node step per UE ...", file=sys.stderr)
    rp = _reservoirpy_streaming(sm, fixes[: at + 1], warm)
    if "pred" in rp:
        rp["max_abs_diff_m"] = float(np.abs(rp.pop("pred") - ours).max())
    rows["reservoirpy"] = rp
    cv = ConstantVelocity(Ytr.shape[1])
    rows["cv"] = _streaming(cv, fixes, warm)
    rows["cv"].pop("pred")
    rows["cv"]["ade_m"] = _streamed_ade(cv, Xte, Yte)
    return {
        "n_ues": args.ues,
        "n_reservoir": args.stream_reservoir,
        "target_s": 0.1,
        "load_avg": [*load0, *os.getloadavg()],
        **rows,
    }


def _bench_windows(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Train windows from 75% of the users and test windows from the rest, each capped and shuffled by ``--seed``."""
    from gcs.data.sources import load_windows
    from gcs.data.windows import split_users

    w, summary = load_windows(args.data, stride=args.stride)
    tr_u, te_u = split_users(sorted(set(w.ue_id.tolist())), 0.25, args.seed)
    rng = np.random.default_rng(args.seed)
    tr_idx = rng.permutation(np.flatnonzero(np.isin(w.ue_id, tr_u)))[: args.train_windows]
    te_idx = rng.permutation(np.flatnonzero(np.isin(w.ue_id, te_u)))[: args.test_windows]
    if tr_idx.size == 0 or te_idx.size == 0:
        raise InputError(f"{args.data}: need windows from both training and test users")
    print(
        f"{summary}; bench on {len(tr_idx)} train / {len(te_idx)} test windows, N_x={args.reservoir}", file=sys.stderr
    )
    return w.X_m[tr_idx], w.Y_m[tr_idx], w.X_m[te_idx], w.Y_m[te_idx]


def _reservoirpy_row(
    m64: EchoStateNetwork,
    pred64: np.ndarray,
    Xtr: np.ndarray,
    Ytr: np.ndarray,
    Xte: np.ndarray,
    Yte: np.ndarray,
    workers: int,
) -> dict[str, Any]:
    """reservoirpy on our float64 reservoir, with how far its states and predictions are from ours."""
    from gcs.predict.metrics import ade_m

    rp = _reservoirpy_side(m64, Xtr, Ytr, Xte, Yte, workers)
    if "missing" not in rp:
        x64, _, _ = m64.run(Xte)
        rp_pred, rp_states = rp.pop("pred"), rp.pop("states")
        rp["ade_m"] = ade_m(rp_pred, Yte)
        rp["state_max_abs_diff"] = float(np.abs(rp_states - x64).max())
        rp["prediction_max_abs_diff_m"] = float(np.abs(rp_pred - pred64).max())
    return rp


def _print_bench(args: argparse.Namespace, out: dict[str, Any], horizon: int) -> None:
    """The bench side by side: our ESN (both dtypes), reservoirpy and constant velocity, then streaming."""
    rp = out["reservoirpy"]
    f32, f64 = out["ours_float32"], out["ours_float64"]
    print(
        f"\nESN N_x={args.reservoir}, {out['train_windows']} train / {out['test_windows']} test windows ({args.data})"
    )
    print(f"{'':28s} {'fit s':>8s} {'predict s':>10s} {'ADE m':>8s}")
    print(f"{'gcs ESN (float32)':28s} {f32['fit_s']:8.2f} {f32['predict_s']:10.2f} {f32['ade_m']:8.1f}")
    print(f"{'gcs ESN (float64)':28s} {f64['fit_s']:8.2f} {f64['predict_s']:10.2f} {f64['ade_m']:8.1f}")
    if "missing" in rp:
        print(f"{'reservoirpy':28s} {'-':>8s} {'-':>10s} {'-':>8s}   ({rp['missing']})")
    else:
        print(
            f"{'reservoirpy ' + rp['version'] + ' (float64)':28s} {rp['fit_s']:8.2f} {rp['predict_s']:10.2f} {rp['ade_m']:8.1f}"
            f"   (same reservoir: max state diff {rp['state_max_abs_diff']:.1e}, max prediction diff {rp['prediction_max_abs_diff_m']:.1e} m)"
        )
    print(f"{'constant velocity':28s} {'-':>8s} {'-':>10s} {out['cv']['ade_m']:8.1f}")
    st = out["streaming"]
    load = " ".join(f"{v:.2f}" for v in st["load_avg"][:3])
    print(
        f"\nstreaming, {st['n_ues']} UEs, one step + {horizon}-step forecast for all (median of "
        f"{st['esn']['repeats']} steps; load average {load}); ADE: the test windows streamed fix by fix"
    )
    print(f"  {'':44s} {'update ms':>9s} {'predict ms':>10s} {'total ms':>8s} {'ADE m':>7s}")

    def row(name: str, r: dict[str, Any], note: str = "") -> None:
        ade = f"{r['ade_m']:7.1f}" if "ade_m" in r else f"{'-':>7s}"
        print(
            f"  {name:44s} {r['update_s'] * 1e3:9.0f} {r['predict_s'] * 1e3:10.0f} {r['total_s'] * 1e3:8.0f} {ade}{note}"
        )

    e = st["esn"]
    verdict = "met" if e["total_s"] < st["target_s"] else "MISSED"
    row(f"gcs ESN N_x={st['n_reservoir']} (columns)", e, f"   (target < {st['target_s'] * 1e3:.0f} ms: {verdict})")
    f32 = st["esn_f32"]
    row("gcs ESN, float32 readout", f32, f"   (max forecast diff {f32['max_abs_diff_m']:.1e} m)")
    ref = st["esn_rows"]
    row("gcs ESN, row by row (the reference)", ref, f"   (max forecast diff {ref['max_abs_diff_m']:.1e} m)")
    rp = st["reservoirpy"]
    if "missing" in rp:
        print(f"  {'reservoirpy':44s} {'-':>9s} {'-':>10s} {'-':>8s} {'-':>7s}   ({rp['missing']})")
    else:
        row(
            f"reservoirpy {rp['version']} (one node step per UE)",
            rp,
            f"   (float64 reservoir: max forecast diff {rp['max_abs_diff_m']:.1e} m)",
        )
    row("constant velocity (300-fix ring buffer)", st["cv"])


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "predict",
        help="ESN vs reservoirpy (equal N_x, equal data) and streaming cost for 10,000 UEs",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  gcs bench predict\n  gcs bench predict --data ../shared/data/geolife --reservoir 1000 --json",
    )
    p.add_argument(
        "--data",
        default="synthetic:40:3",
        help="GeoLife folder, CSV, or synthetic[:N[:HOURS[:SEED]]] (default synthetic:40:3)",
    )
    p.add_argument("--reservoir", type=int, default=500, help="N_x for the reservoirpy comparison (default 500)")
    p.add_argument("--stride", type=int, default=10)
    p.add_argument("--train-windows", type=int, default=1000)
    p.add_argument("--test-windows", type=int, default=500)
    p.add_argument("--ues", type=int, default=10000, help="UEs in the streaming benchmark")
    p.add_argument("--stream-reservoir", type=int, default=500, help="N_x in the streaming benchmark")
    p.add_argument("--stream-repeats", type=int, default=9, help="timed streaming steps (the median is shown)")
    p.add_argument("--workers", type=int, default=1, help="reservoirpy joblib workers")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_predict)
