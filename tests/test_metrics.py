"""Control metrics against analytic signals, masks and early ends, and the statistics across seeds."""

import math

import numpy as np
import pytest

from baselines import metrics as M

DT = 0.02


def _const_error(n: int, c: tuple[float, float, float], batch: tuple[int, ...] = ()) -> np.ndarray:
    return np.broadcast_to(np.asarray(c, dtype=float), (n, *batch, 3)).copy()


# ----------------------------------------------------------------------------------------- angles

def test_wrap_angle_range_and_values():
    np.testing.assert_allclose(M.wrap_angle([0.1, 2 * math.pi + 0.1, -2 * math.pi - 0.1, 7 * math.pi]),
                               [0.1, 0.1, -0.1, -math.pi], atol=1e-12)
    assert M.wrap_angle(math.pi) == -math.pi  # half-open at +π
    a = np.concatenate([np.random.default_rng(0).uniform(-1e3, 1e3, 10_000),
                        [np.nextafter(-math.pi, -4.0), -math.pi, np.nextafter(math.pi, 4.0)]])
    w = M.wrap_angle(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-9)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-9)
    assert np.isnan(M.wrap_angle([np.nan, np.inf])).all()


# ----------------------------------------------------------------------------------------- error metrics

def test_constant_error_matches_discrete_conventions_exactly():
    n, c = 50, (0.3, -0.4, 0.2)
    e = _const_error(n, c, (2,))
    d = n * DT
    absc = np.array([0.3, 0.4, 0.2, 0.5])  # |e_x|, |e_y|, |e_φ|, ‖(e_x, e_y)‖
    np.testing.assert_allclose(M.rmse(e), np.broadcast_to(absc, (2, 4)), rtol=1e-12)
    np.testing.assert_allclose(M.max_abs(e), np.broadcast_to(absc, (2, 4)), rtol=1e-12)
    np.testing.assert_allclose(M.iae(e, dt=DT), np.broadcast_to(absc * d, (2, 4)), rtol=1e-12)
    # Right Riemann sum with t_k = (k+1)·dt: Σ t_k·c·dt = c·D·(D+dt)/2, → c·D²/2.
    itae = M.itae(e, dt=DT)
    np.testing.assert_allclose(itae, np.broadcast_to(absc * d * (d + DT) / 2, (2, 4)), rtol=1e-12)
    np.testing.assert_allclose(itae, np.broadcast_to(absc * d**2 / 2, (2, 4)), rtol=DT / d + 1e-12)


def test_sinusoid_rmse_over_whole_periods():
    amp, per, n_per = 0.7, 25, 4  # 25 samples per period, 4 periods
    t = (np.arange(per * n_per) + 1) * DT
    s = amp * np.sin(2 * math.pi * t / (per * DT))
    e = np.stack([s, 0.5 * s, 0.1 * s], axis=-1)
    np.testing.assert_allclose(M.rmse(e), amp / math.sqrt(2) * np.array([1, 0.5, 0.1, math.hypot(1, 0.5)]),
                               rtol=1e-12)
    assert 0.99 * amp < M.max_abs(e)[0] <= amp  # samples miss the crest by < 2π/25/2 rad


def test_heading_error_is_wrapped():
    e = _const_error(10, (0.0, 0.0, 2 * math.pi + 0.1))
    assert M.rmse(e)[2] == pytest.approx(0.1)
    assert M.max_abs(e)[2] == pytest.approx(0.1)
    assert M.iae(e, dt=DT)[2] == pytest.approx(0.1 * 10 * DT)
    e[:, 2] = -4 * math.pi - 0.1
    assert M.max_abs(e)[2] == pytest.approx(0.1)


def test_time_axis_argument():
    rng = np.random.default_rng(1)
    e = rng.normal(size=(30, 4, 3))
    valid = np.arange(30)[:, None] < np.array([30, 12, 5, 1])
    ref = {f.__name__: f(e, valid=valid, **kw) for f, kw in
           ((M.rmse, {}), (M.iae, {"dt": DT}), (M.itae, {"dt": DT}), (M.max_abs, {}))}
    eb, vb = e.transpose(1, 0, 2), valid.T
    for f, kw in ((M.rmse, {}), (M.iae, {"dt": DT}), (M.itae, {"dt": DT}), (M.max_abs, {})):
        np.testing.assert_allclose(f(eb, valid=vb, axis=1, **kw), ref[f.__name__], rtol=1e-14)
        np.testing.assert_allclose(f(eb, valid=vb, axis=-2, **kw), ref[f.__name__], rtol=1e-14)


# ----------------------------------------------------------------------------------------- masks

def test_length_and_valid_mask_agree_and_ignore_the_tail():
    rng = np.random.default_rng(2)
    e = rng.normal(size=(40, 3, 3))
    length = np.array([40, 17, 3])
    e[17:, 1] = np.nan  # garbage past the end
    e[3:, 2] = 1e6
    valid = np.arange(40)[:, None] < length
    for f, kw in ((M.rmse, {}), (M.iae, {"dt": DT}), (M.itae, {"dt": DT}), (M.max_abs, {}),
                  (M.late_rmse, {"dt": DT, "window": 0.1})):
        by_len, by_mask = f(e, length=length, **kw), f(e, valid=valid, **kw)
        np.testing.assert_array_equal(by_len, by_mask)
        for b, n in enumerate(length):
            np.testing.assert_allclose(by_len[b], f(e[:n, b], **kw), rtol=1e-14)
    np.testing.assert_allclose(M.iae(e, dt=DT, length=length)[2], M.iae(e[:3, 2], dt=DT))


def test_itae_time_counts_from_episode_start_under_a_mask():
    e = _const_error(10, (1.0, 0.0, 0.0))
    valid = np.zeros(10, dtype=bool)
    valid[[2, 5]] = True
    assert M.itae(e, dt=DT, valid=valid)[0] == pytest.approx((3 + 6) * DT * DT)


def test_empty_valid_part_gives_nan():
    e = _const_error(5, (1.0, 1.0, 1.0), (2,))
    for f, kw in ((M.rmse, {}), (M.iae, {"dt": DT}), (M.itae, {"dt": DT}), (M.max_abs, {}),
                  (M.late_rmse, {"dt": DT, "window": DT})):
        out = f(e, length=np.array([0, 5]), **kw)
        assert np.isnan(out[0]).all() and np.isfinite(out[1]).all()
    tau = np.ones((5, 2, 4))
    assert np.isnan(M.chattering_index(tau, dt=DT, length=np.array([1, 5]))[0])
    assert np.isnan(M.control_effort(tau, length=np.array([0, 5]))[0])


def test_nonfinite_sample_cuts_the_valid_part():
    rng = np.random.default_rng(3)
    e = rng.normal(size=(20, 3))
    e_bad = e.copy()
    e_bad[8, 1] = np.inf
    e_bad[12, 0] = -3.0  # finite again after the blow-up: still ignored
    np.testing.assert_array_equal(M.rmse(e_bad), M.rmse(e, length=8))
    np.testing.assert_array_equal(M.max_abs(e_bad), M.max_abs(e, length=8))
    # A NaN outside the mask does not cut anything.
    valid = np.ones(20, dtype=bool)
    valid[8] = False
    np.testing.assert_allclose(M.rmse(e_bad, valid=valid)[0], np.sqrt(np.mean(np.delete(e_bad[:, 0], 8) ** 2)))


def test_late_window_selection():
    n = 200  # 4 s
    e = _const_error(n, (1.0, 0.0, 0.5))
    e[-100:] = (0.1, 0.0, 0.05)  # the last 2 s
    np.testing.assert_allclose(M.late_rmse(e, dt=DT, window=2.0), [0.1, 0.0, 0.05, 0.1], rtol=1e-12)
    np.testing.assert_allclose(M.late_rmse(e, dt=DT, window=2.0 + DT)[0], math.sqrt((1 + 100 * 0.01) / 101))
    # The window ends at each episode's own last valid sample.
    e2 = np.stack([e, e], axis=1)
    e2[50:150, 1, 0] = 0.2
    out = M.late_rmse(e2, dt=DT, window=1.0, length=np.array([200, 150]))
    np.testing.assert_allclose(out[:, 0], [0.1, 0.2], rtol=1e-12)
    # A window longer than the valid part covers all of it.
    np.testing.assert_allclose(M.late_rmse(e, dt=DT, window=100.0), M.rmse(e), rtol=1e-12)
    with pytest.raises(ValueError, match="window"):
        M.late_rmse(e, dt=DT, window=DT / 2)


# ----------------------------------------------------------------------------------------- torques

def test_torque_square_wave_total_variation():
    n, half = 100, 5  # 100 samples, sign switch every 5: 19 switches
    amp = np.array([1.0, 2.0, 0.5, 3.0])
    sign = np.where((np.arange(n) // half) % 2 == 0, 1.0, -1.0)
    tau = sign[:, None] * amp
    switches = np.count_nonzero(np.diff(sign))
    assert switches == 19
    expected = switches * 2 * amp.sum() / ((n - 1) * DT)
    assert M.chattering_index(tau, dt=DT) == pytest.approx(expected, rel=1e-12)
    assert M.control_effort(tau) == pytest.approx(np.sum(amp**2), rel=1e-12)
    # Only the valid pairs count, over their own duration.
    assert M.chattering_index(tau, dt=DT, length=11) == pytest.approx(2 * 2 * amp.sum() / (10 * DT))


def test_torque_ramp_chattering_is_its_slope():
    rate = np.array([0.5, -1.0, 2.0, 0.0])  # N·m/s
    tau = ((np.arange(60) + 1) * DT)[:, None] * rate
    assert M.chattering_index(tau, dt=DT) == pytest.approx(np.abs(rate).sum(), rel=1e-12)


def test_saturation_ratio_of_a_clipped_signal():
    lim, n = 5.0, 100
    t = (np.arange(n) + 1) / n
    raw = 8.0 * np.sin(2 * math.pi * t)[:, None] * np.array([1.0, 0.5, -1.0, 0.2])
    tau = np.clip(raw, -lim, lim)
    expected = np.count_nonzero(np.abs(raw) >= lim) / (4 * n)
    assert 0 < expected < 0.5
    assert M.saturation_ratio(tau, limit=lim) == pytest.approx(expected)
    # A sample a hair under the limit (float round-off) counts; a clear one does not.
    tau2 = np.zeros((2, 4))
    tau2[0, 0], tau2[1, 1] = lim - 1e-12, lim - 1e-3
    assert M.saturation_ratio(tau2, limit=lim) == pytest.approx(1 / 8)
    assert M.saturation_ratio(tau2, limit=lim, tol=0.0) == 0.0
    # A limit per episode.
    both = np.stack([tau, tau], axis=1)
    np.testing.assert_allclose(M.saturation_ratio(both, limit=np.array([lim, 100.0])), [expected, 0.0])


def test_observer_error():
    rng = np.random.default_rng(4)
    ft = rng.normal(size=(30, 2, 3))
    fh = ft + np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(M.observer_error(fh, ft), np.broadcast_to([0.1, 0.2, 0.3], (2, 3)), rtol=1e-10)
    fh[10:, 1] = 99.0
    np.testing.assert_allclose(M.observer_error(fh, ft, length=np.array([30, 10]))[1], [0.1, 0.2, 0.3], rtol=1e-10)


# ----------------------------------------------------------------------------------------- per episode

def test_episode_metrics_keys_values_and_failure_flags():
    rng = np.random.default_rng(5)
    T, B = 150, 3
    e = rng.normal(scale=0.05, size=(T, B, 3))
    tau = np.clip(rng.normal(scale=3.0, size=(T, B, 4)), -5, 5)
    length = np.array([T, 90, T])
    tau[40, 2, 3] = np.nan  # blow-up of the third episode
    out = M.episode_metrics(e, tau, dt=DT, limit=5.0, late_window=1.0, length=length)
    assert tuple(out) == M.EPISODE_KEYS
    assert {"rmse_x", "rmse_y", "rmse_phi", "rmse_pos", "iae_pos", "itae_pos", "max_pos", "max_phi",
            "late_rmse_pos", "late_rmse_phi", "effort", "chattering", "saturation", "failed",
            "obs_err_x", "obs_err_y", "obs_err_phi", "duration", "n_valid"} <= set(out)
    assert all(v.shape == (B,) for v in out.values())
    np.testing.assert_array_equal(out["failed"], [False, True, True])
    np.testing.assert_array_equal(out["n_valid"], [T, 90, 40])
    np.testing.assert_allclose(out["duration"], np.array([T, 90, 40]) * DT)
    assert np.isnan(out["obs_err_x"]).all()
    eff = np.array([T, 90, 40])
    for b, n in enumerate(eff):
        np.testing.assert_allclose(out["rmse_pos"][b], M.rmse(e[:n, b])[3], rtol=1e-14)
        np.testing.assert_allclose(out["itae_phi"][b], M.itae(e[:n, b], dt=DT)[2], rtol=1e-14)
        np.testing.assert_allclose(out["late_rmse_x"][b], M.late_rmse(e[:n, b], dt=DT, window=1.0)[0])
        np.testing.assert_allclose(out["saturation"][b], M.saturation_ratio(tau[:n, b], limit=5.0))
        np.testing.assert_allclose(out["chattering"][b], M.chattering_index(tau[:n, b], dt=DT))
    # An explicit flag overrides the early-end inference; the NaN cut still flags.
    out2 = M.episode_metrics(e, tau, dt=DT, limit=5.0, late_window=1.0, length=length,
                             diverged=np.array([True, False, False]))
    np.testing.assert_array_equal(out2["failed"], [True, False, True])
    ft = rng.normal(size=(T, B, 3))
    out3 = M.episode_metrics(e, tau, dt=DT, limit=5.0, late_window=1.0, F_hat=ft + 0.25, F_true=ft)
    np.testing.assert_allclose(out3["obs_err_phi"], 0.25, rtol=1e-10)
    single = M.episode_metrics(e[:, 0], tau[:, 0], dt=DT, limit=5.0, late_window=1.0)
    assert single["rmse_x"].shape == () and not single["failed"]


# ----------------------------------------------------------------------------------------- statistics

def test_bootstrap_ci_contains_mean_is_deterministic_and_shrinks():
    rng = np.random.default_rng(6)
    small, large = rng.normal(2.0, 1.0, 16), rng.normal(2.0, 1.0, 1024)
    ci = M.bootstrap_ci(small, rng=7)
    assert ci.mean == pytest.approx(small.mean())
    assert ci.low < ci.mean < ci.high
    assert M.bootstrap_ci(small, rng=7) == ci
    assert M.bootstrap_ci(small, rng=np.random.default_rng(7)) == ci
    assert M.bootstrap_ci(small, rng=8) != ci
    ci_l = M.bootstrap_ci(large, rng=7)
    assert (ci_l.high - ci_l.low) < (ci.high - ci.low) / 4  # ~1/√n: 8× narrower
    assert M.bootstrap_ci(small, rng=7, level=0.5).high < ci.high
    assert M.bootstrap_ci([3.0], rng=0) == (3.0, 3.0, 3.0)


def test_nan_policies():
    x = np.array([1.0, np.nan, 3.0, 5.0])
    assert all(math.isnan(v) for v in M.bootstrap_ci(x, rng=0))
    assert M.bootstrap_ci(x, rng=0, nan_policy="omit") == M.bootstrap_ci(x[~np.isnan(x)], rng=0)
    assert math.isnan(M.cvar(x))
    assert M.cvar(x, alpha=1 / 3, nan_policy="omit") == pytest.approx(5.0)
    with pytest.raises(ValueError, match="x contains NaN"):
        M.cvar(x, nan_policy="raise")
    with pytest.raises(ValueError, match="nan_policy"):
        M.cvar(x, nan_policy="drop")
    assert math.isnan(M.cvar([np.nan], nan_policy="omit"))
    assert M.cvar([1.0, np.inf, 2.0], alpha=0.5) == math.inf  # a diverged score ranks worst


def test_cvar_on_a_known_array():
    x = np.arange(1.0, 11.0)[::-1].copy()  # order must not matter
    assert M.cvar(x) == pytest.approx(9.5)  # mean of {10, 9}
    assert M.cvar(x, alpha=0.3) == pytest.approx(9.0)
    assert M.cvar(x, alpha=0.25) == pytest.approx((10 + 9 + 0.5 * 8) / 2.5)
    assert M.cvar(x, alpha=0.05) == pytest.approx(10.0)
    assert M.cvar(x, alpha=1.0) == pytest.approx(5.5)
    with pytest.raises(ValueError, match="alpha"):
        M.cvar(x, alpha=0.0)


def test_paired_difference_and_win_rate():
    b = np.array([2.0, 2.0, 1.0, 5.0])
    a = np.array([1.0, 2.0, 3.0, 4.0])
    pd = M.paired_difference(a, b, rng=0)
    assert pd.mean == pytest.approx(0.0) and pd.n == 4
    assert pd.win_rate == pytest.approx(2.5 / 4)  # wins on pairs 0 and 3, tie on 1
    assert pd.low <= pd.mean <= pd.high
    better = M.paired_difference(b - 1.0, b, rng=0)
    assert better == (-1.0, -1.0, -1.0, 1.0, 4)
    assert M.paired_difference(b, b - 1.0, rng=0).win_rate == 0.0
    assert M.paired_difference([np.inf, 1.0], [np.inf, 2.0], rng=0).win_rate == 0.75
    with_nan = M.paired_difference(np.append(a, np.nan), np.append(b, 0.0), rng=0, nan_policy="omit")
    assert with_nan == pd
    assert math.isnan(M.paired_difference(np.append(a, np.nan), np.append(b, 0.0), rng=0).mean)
    assert M.paired_difference(a, b, rng=3) == M.paired_difference(a, b, rng=3)


# ----------------------------------------------------------------------------------------- validation

@pytest.mark.parametrize(("call", "param"), [
    (lambda: M.rmse(np.zeros((5, 2))), "e"),
    (lambda: M.rmse(np.zeros(3)), "e"),
    (lambda: M.rmse(np.zeros((0, 3))), "e"),
    (lambda: M.rmse(np.zeros((5, 3)), axis=1), "axis"),
    (lambda: M.rmse(np.zeros((5, 2, 3)), valid=np.ones((5, 3), bool)), "valid"),
    (lambda: M.rmse(np.zeros((5, 3)), valid=np.ones(5)), "valid"),
    (lambda: M.rmse(np.zeros((5, 2, 3)), length=np.array([1, 6])), "length"),
    (lambda: M.rmse(np.zeros((5, 2, 3)), length=np.array([1.0, 2.0])), "length"),
    (lambda: M.rmse(np.zeros((5, 2, 3)), length=np.array([1, 2, 3])), "length"),
    (lambda: M.rmse(np.zeros((5, 3)), length=2, valid=np.ones(5, bool)), "valid and length"),
    (lambda: M.iae(np.zeros((5, 3)), dt=0.0), "dt"),
    (lambda: M.itae(np.zeros((5, 3)), dt=math.nan), "dt"),
    (lambda: M.chattering_index(np.zeros((5, 3)), dt=DT), "tau"),
    (lambda: M.control_effort(np.zeros((5, 2, 5))), "tau"),
    (lambda: M.saturation_ratio(np.zeros((5, 4)), limit=0.0), "limit"),
    (lambda: M.saturation_ratio(np.zeros((5, 2, 4)), limit=np.ones(3)), "limit"),
    (lambda: M.saturation_ratio(np.zeros((5, 4)), limit=1.0, tol=-1.0), "tol"),
    (lambda: M.observer_error(np.zeros((5, 3)), np.zeros((6, 3))), "F_hat and F_true"),
    (lambda: M.episode_metrics(np.zeros((5, 3)), np.zeros((6, 4)), dt=DT, limit=1, late_window=DT),
     "e and tau"),
    (lambda: M.episode_metrics(np.zeros((5, 3)), np.zeros((5, 4)), dt=DT, limit=1, late_window=DT,
                               F_hat=np.zeros((5, 3))), "F_hat and F_true"),
    (lambda: M.episode_metrics(np.zeros((5, 3)), np.zeros((5, 4)), dt=DT, limit=1, late_window=DT,
                               diverged=np.array([1])), "diverged"),
    (lambda: M.bootstrap_ci(np.zeros((3, 2)), rng=0), "x"),
    (lambda: M.bootstrap_ci([], rng=0), "x"),
    (lambda: M.bootstrap_ci([1.0], rng=0, n_boot=0), "n_boot"),
    (lambda: M.bootstrap_ci([1.0], rng=0, level=1.0), "level"),
    (lambda: M.bootstrap_ci([1.0], rng=None), "rng"),
    (lambda: M.paired_difference([1.0, 2.0], [1.0], rng=0), "a and b"),
])
def test_bad_arguments_raise_value_error_naming_the_parameter(call, param):
    with pytest.raises(ValueError, match=param):
        call()
