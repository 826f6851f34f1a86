"""The learned predictor (services/prediction/lstm.py) on hand-made tracks, and the study's pieces that need no
data: resampling to the model's 0.4 s steps, the linear fallback for short and static tracks, a clear error for
a bad weights file, σ calibration, a seeded training smoke run.  The ETH/UCY figures are in
docs/prediction.md (`pillars eval prediction`); the data itself is tests/data/test_ethucy.py's."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from common.config import PillarsConfig
from pillars.cli import build_parser
from pillars.study.prediction.data import MAX_NEIGHBOURS, Windows
from pillars.study.prediction.train import calibrate_sigma, coverage, train_one
from services.prediction import lstm
from services.prediction.algorithms import PREDICTORS
from services.prediction.linear import ConstantVelocityPredictor, Observation


@pytest.fixture
def cv_weights(tmp_path):
    """A network whose offsets are zero: exactly constant velocity from the last 0.4 s step, σ = 0.5 m raw."""
    torch.manual_seed(0)
    net = lstm.TrajectoryLSTM()
    last = net.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
        last.bias.view(lstm.PRED_LEN, 3)[:, 2] = math.log(math.e ** 0.5 - 1)      # softplus -> 0.5
    return lstm.save_weights(net, tmp_path / "cv.pt", [1.0 + 0.1 * k for k in range(lstm.PRED_LEN)])


def walker(id_, t_end, rate=0.1, v=(1.0, 0.5), p0=(0.0, 0.0), label="person"):
    n = int(round(t_end / rate))
    return [Observation(id_, k * rate, p0[0] + v[0] * k * rate, p0[1] + v[1] * k * rate, label)
            for k in range(n + 1)]


def test_resampling_from_the_pipeline_rate_to_the_model_step():
    t = np.arange(0, 3.01, 0.1) + np.random.default_rng(0).uniform(-0.02, 0.02, 31)   # jittered 10 Hz stamps
    hist = np.stack([t, 2.0 * t + 1.0, -0.5 * t], axis=-1)
    out = lstm.resample(hist, t[-1])
    want_t = t[-1] - 0.4 * np.arange(7, -1, -1)
    np.testing.assert_allclose(out, np.stack([2.0 * want_t + 1.0, -0.5 * want_t], axis=-1), atol=1e-12)
    assert out.shape == (8, 2) and out[-1, 0] == pytest.approx(hist[-1, 1])


def test_a_straight_walker_at_10_hz_goes_through_the_model(cv_weights):
    p = lstm.LstmPredictor(horizon=6.0, n_pred=12, n_past=5, stale_after=3.0, weights=cv_weights)
    p.observe(walker(1, 3.0))
    now = 3.1                                        # published 0.1 s after the newest observation
    (tr,) = p.predict(now)
    assert p.last_sources == {1: "lstm"}
    for pt in tr.points:                             # beyond 4.8 s too (the last step's velocity carried on)
        a = now - 3.0 + pt.t
        assert (pt.x, pt.y) == (pytest.approx(3.0 + 1.0 * a, abs=1e-4), pytest.approx(1.5 + 0.5 * a, abs=1e-4))
    sig = [pt.sigma for pt in tr.points]
    assert sig[0] == pytest.approx(0.05 + 0.25 * (0.5 - 0.05), rel=0.01)   # 0.1 s into step 1: sigma_p -> 0.5 m
    assert all(b > a for a, b in zip(sig, sig[1:]))
    assert (tr.vx, tr.vy) == (pytest.approx(1.0), pytest.approx(0.5))              # the tracked velocity


def test_short_static_and_stale_tracks_are_the_linear_predictors(cv_weights):
    kw = dict(horizon=4.0, n_pred=4, n_past=5, stale_after=1.0)
    p = lstm.LstmPredictor(**kw, weights=cv_weights)
    ref = ConstantVelocityPredictor(**kw)
    obs = walker(1, 2.0) + walker(2, 3.0, v=(0, 0), label="object") + walker(3, 3.0)
    p.observe(obs)
    ref.observe(obs)
    got = {t.id: t for t in p.predict(3.0)}
    want = {t.id: t for t in ref.predict(3.0)}
    assert p.last_sources == {1: "linear", 2: "linear", 3: "lstm"}     # 1: 2 s of track < 2.8 s; 2: a marker
    assert got[1] == want[1] and got[2] == want[2]
    assert got[3] != want[3]
    assert p.predict(4.5) == [] and p.tracked_ids == [] and not p._hist      # all stale: forgotten


def test_neighbours_come_from_the_other_tracks(cv_weights):
    p = lstm.LstmPredictor(weights=cv_weights)
    p.observe(walker(1, 3.0) + walker(2, 3.0, p0=(1.0, 0.0)) + walker(3, 3.0, p0=(50.0, 0.0)))
    me = lstm.resample(np.asarray(p._hist[1]), 3.0)[-1]
    states = p._mover_states({i: np.asarray(h) for i, h in p._hist.items()})
    P, V, M = p._neighbours(1, 3.0, me, states)
    assert M.tolist() == [True] + [False] * (MAX_NEIGHBOURS - 1)          # id 3 is 47 m away
    np.testing.assert_allclose(P[0], [4.0, 1.5], atol=1e-9)
    np.testing.assert_allclose(V[0], [1.0, 0.5], atol=1e-9)


def test_the_shipped_model_predicts_a_straight_walker_straight():
    p = PREDICTORS.make("lstm", PillarsConfig().prediction.model_copy(update={"algo": "lstm"}))
    p.observe(walker(1, 3.2, v=(1.3, 0.0)))
    (tr,) = p.predict(3.2)
    assert p.last_sources == {1: "lstm"}
    for pt in tr.points:
        x_cv = 1.3 * 3.2 + 1.3 * pt.t
        assert abs(pt.y) < 0.05 + 0.05 * pt.t and abs(pt.x - x_cv) < 0.1 + 0.1 * pt.t, pt
    assert tr.points[-1].sigma > tr.points[1].sigma > 0


@pytest.mark.parametrize("content, match", [
    (None, "not found"),
    (b"\x00garbage", "cannot be read"),
    ("dict", "not a pillars-trajectory-lstm/1 file"),
])
def test_a_bad_weights_file_is_named(tmp_path, content, match):
    path = tmp_path / "w.pt"
    if content == "dict":
        torch.save({"format": "something else"}, path)
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(lstm.WeightsError, match=match) as e:
        lstm.LstmPredictor(weights=path)
    assert str(path) in str(e.value)


def test_weights_that_do_not_fit_are_named(tmp_path, cv_weights):
    blob = torch.load(cv_weights, weights_only=True)
    blob["sizes"]["hidden"] = 32
    torch.save(blob, tmp_path / "w.pt")
    with pytest.raises(lstm.WeightsError, match="do not fit"):
        lstm.load_weights(tmp_path / "w.pt")


@pytest.mark.parametrize("weights", ["shipped", "random"])
def test_the_numpy_forward_pass_is_the_networks(weights):
    """The loop runs the network in numpy (NumpyTrajectoryLSTM); it must compute what torch computes: walkers
    at random, standing ones included (the mean-step frame), with and without neighbours."""
    if weights == "shipped":
        net, _ = lstm.load_weights()
    else:
        torch.manual_seed(3)
        net = lstm.TrajectoryLSTM().eval()
    fwd = lstm.NumpyTrajectoryLSTM(net)
    rng = np.random.default_rng(1)
    B = 7
    start = rng.uniform(-5, 5, (B, 1, 2))
    step = rng.normal(0, 0.4, (B, 1, 2))
    step[0] = 0.0                                         # a standing walker
    obs = start + step * np.arange(lstm.OBS_LEN)[None, :, None] + rng.normal(0, 0.03, (B, lstm.OBS_LEN, 2))
    P = rng.uniform(-6, 6, (B, MAX_NEIGHBOURS, 2))
    V = rng.normal(0, 1.0, (B, MAX_NEIGHBOURS, 2))
    M = rng.random((B, MAX_NEIGHBOURS)) < 0.5
    M[1] = False                                          # no neighbour at all
    with torch.inference_mode():
        tp, ts = net(*(torch.from_numpy(x.astype(np.float32)) for x in (obs, P, V)), torch.from_numpy(M))
    npp, nps = fwd(obs, P, V, M)
    assert np.allclose(npp, tp.numpy(), atol=2e-4) and np.allclose(nps, ts.numpy(), atol=2e-4, rtol=1e-4)
    # no neighbours passed at all: the social part is zeros
    with torch.inference_mode():
        tp0, _ = net(torch.from_numpy(obs.astype(np.float32)), torch.zeros(B, 0, 2), torch.zeros(B, 0, 2),
                     torch.zeros(B, 0, dtype=torch.bool))
    assert np.allclose(fwd(obs, np.zeros((B, 0, 2)), np.zeros((B, 0, 2)), np.zeros((B, 0), bool))[0],
                       tp0.numpy(), atol=2e-4)


def test_calibration_finds_the_scale_of_gaussian_errors():
    rng = np.random.default_rng(1)
    raw = np.full((20000, 12), 0.5)
    true_sigma = 0.5 * np.linspace(0.5, 3.0, 12)
    err = np.linalg.norm(rng.normal(size=(20000, 12, 2)) * true_sigma[None, :, None], axis=-1)
    scale = calibrate_sigma(err, raw)
    np.testing.assert_allclose(scale * 0.5, true_sigma, rtol=0.05)
    c1, c2 = coverage(err, raw * scale)
    assert c1 == pytest.approx(0.393, abs=0.02) and c2 == pytest.approx(0.865, abs=0.02)


def _toy_windows(n=64, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(0, 1, (n, 1, 2))
    t = 0.4 * np.arange(20)[None, :, None]
    tr = v * t + rng.normal(0, 0.02, (n, 20, 2))
    z = np.zeros((n, MAX_NEIGHBOURS, 2))
    return Windows(tr[:, :8], tr[:, 8:], z, z.copy(), np.zeros((n, MAX_NEIGHBOURS), bool), np.zeros(n, int), ["toy"])


def test_training_is_seeded():
    torch.set_num_threads(1)
    runs = [train_one(_toy_windows(), _toy_windows(32, 1), epochs=1, seed=3, batch=16, max_steps=4,
                      log=lambda s: None)[0] for _ in range(2)]
    for a, b in zip(runs[0].state_dict().values(), runs[1].state_dict().values()):
        assert torch.equal(a, b)


def test_the_cli_has_train_and_eval_prediction():
    a = build_parser().parse_args(["train", "prediction", "--splits", "zara1", "--epochs", "2"])
    assert a.splits == ["zara1"] and a.epochs == 2 and a.threads == 1
    a = build_parser().parse_args(["eval", "prediction", "--out", "x.md"])
    assert a.out == "x.md" and a.loop


def test_each_learned_point_s_sigma_covers_the_linear_point(cv_weights, tmp_path):
    """A model that has walkers slow down (offsets against the walking direction) disagrees with constant
    velocity: with cover_linear each point's σ is hypot(σ_model, distance to the linear point), so a circle of
    body + σ round the learned point holds the body on its constant-velocity track."""
    net, meta = lstm.load_weights(cv_weights)
    with torch.no_grad():
        net.head[-1].bias.view(lstm.PRED_LEN, 3)[:, 0] = -0.05 * torch.arange(1.0, lstm.PRED_LEN + 1)  # falls behind
    slow = lstm.save_weights(net, tmp_path / "slow.pt", meta["sigma_scale"])
    kw = dict(horizon=4.0, n_pred=4, n_past=5, stale_after=3.0, weights=slow)
    covered, bare = lstm.LstmPredictor(**kw), lstm.LstmPredictor(**kw, cover_linear=False)
    obs = walker(1, 3.0, v=(0.25, 0.0))
    for p in (covered, bare):
        p.observe(obs)
    (c,), (b,) = covered.predict(3.0), bare.predict(3.0)
    (lin,) = covered.cv.predict(3.0)
    assert covered.last_sources == bare.last_sources == {1: "lstm"}
    d = [math.hypot(q.x - r.x, q.y - r.y) for q, r in zip(b.points, lin.points)]
    assert d[-1] > 0.1                                          # the model does trail constant velocity
    for qc, qb, dist in zip(c.points, b.points, d):
        assert (qc.x, qc.y) == (qb.x, qb.y)                     # the learned points stay the model's
        assert qc.sigma == pytest.approx(math.hypot(qb.sigma, dist), rel=1e-9)
    assert lstm.LstmPredictor.from_config(PillarsConfig().prediction.model_copy(
        update={"lstm_weights": str(slow)})).cover_linear is True      # on by default
