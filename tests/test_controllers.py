"""Contracts of the controllers: observer, reaching law, allocation, closed loop, policy interface."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import quad

import mecanum_env  # noqa: F401  (registers MecanumTrack-v0)
from baselines import CONTROLLERS, PAPER_GAINS, ControllerPolicy, Geometry, make_policy
from baselines.allocation import allocate, implied_alpha, unallocate
from baselines.controllers import IPD, double_power
from baselines.observer import LESO, estimation_error_bound, leso_gains
from baselines.rollout import rollout
from mecanum_env import RobotParams
from mecanum_env import dynamics as dyn
from mecanum_env.dynamics import inverse_rows

H = 1e-3
RNG = np.random.default_rng(7)


# -- observer on a test-local double integrator ---------------------------------------------------
def _run_observer(f_of_t, f_int, *, omega0, alpha=1.2, t_end=3.0, h=H, method="exact"):
    """x1' = F(t) + α u with u held over each period; x1 sampled exactly. Returns t, F̂, x̂1, F, x1."""
    n = round(t_end / h)
    t = np.arange(n + 1) * h
    u = np.stack([np.sin(1.3 * t), np.cos(0.7 * t), 0.5 * np.ones_like(t)], -1)  # a known, varying control
    x1 = np.zeros((n + 1, 3))
    x1[0] = [0.1, -0.2, 0.3]
    for k in range(n):  # exact: ∫F analytically, α u held
        x1[k + 1] = x1[k] + (f_int(t[k + 1]) - f_int(t[k])) + h * alpha * u[k]
    obs = LESO(omega0=omega0, alpha=alpha, dt=h, method=method)
    f_hat = np.zeros((n + 1, 3))
    x1_hat = np.zeros((n + 1, 3))
    for k in range(n + 1):
        f_hat[k] = obs.update(x1[k][None], (u[k - 1] if k else np.zeros(3))[None])[0]
        x1_hat[k] = obs.x1_hat[0]
    return t, f_hat, x1_hat, np.array([f_of_t(tk) for tk in t]), x1


def test_discrete_observer_poles_are_the_continuous_double_pole_mapped():
    for omega0, h in ((100.0, 1e-3), (50.0, 1e-3), (500.0, 1e-2)):
        l1, l2 = leso_gains(omega0, h)
        phi = np.array([[1.0, h], [0.0, 1.0]])
        a_err = (np.eye(2) - np.array([[l1], [l2]]) @ np.array([[1.0, 0.0]])) @ phi
        np.testing.assert_allclose(np.linalg.eigvals(a_err), [math.exp(-omega0 * h)] * 2, rtol=1e-6)
    # small ω0 h: the gains are h·β1, h·β2 of eq. 34
    l1, l2 = leso_gains(100.0, 1e-6)
    np.testing.assert_allclose([l1 / 1e-6, l2 / 1e-6], [200.0, 1e4], rtol=1e-3)


@pytest.mark.parametrize("omega0", [50.0, 100.0])
def test_observer_converges_to_a_constant_lumped_term(omega0):
    f0 = np.array([0.7, -0.3, 2.0])
    t, f_hat, x1_hat, f, x1 = _run_observer(lambda _t: f0, lambda tt: f0 * tt, omega0=omega0, t_end=1.0)
    # eq. 35 with f = 0: no steady-state error; the double pole gives (1 + ω0 t) e^{-ω0 t} decay
    late = t > 0.5
    np.testing.assert_allclose(f_hat[late], f[late], atol=1e-9)
    np.testing.assert_allclose(x1_hat[late], x1[late], atol=1e-9)
    k = round(10.0 / omega0 / H)
    bound = 1.05 * (1 + omega0 * t[k] + (omega0 * t[k]) ** 2) * math.exp(-omega0 * t[k]) * np.abs(f0)
    assert np.all(np.abs(f_hat[k] - f0) <= bound)


@pytest.mark.parametrize("omega0,w", [(50.0, 5.0), (100.0, 5.0), (100.0, 2.0)])
def test_observer_tracks_a_sinusoidal_lumped_term_within_eq36(omega0, w):
    amp = np.array([1.0, 0.5, 2.0])
    t, f_hat, x1_hat, f, x1 = _run_observer(lambda tt: amp * np.sin(w * tt), lambda tt: amp * (1 - np.cos(w * tt)) / w,
                                            omega0=omega0, t_end=4.0 * 2 * math.pi / w)
    late = t > t[-1] / 2
    err_f = np.abs(f_hat[late] - f[late]).max(axis=0)
    err_x = np.abs(x1_hat[late] - x1[late]).max(axis=0)
    bx, bf = estimation_error_bound(omega0, amp * w, amp * w**2)
    assert np.all(err_f <= bf), (err_f, bf)
    assert np.all(err_x <= bx), (err_x, bx)
    # and it is the continuous observer's steady state |s (s + 2ω0)/(s + ω0)²| at s = jw, to 5 %
    s = 1j * w
    expected = amp * abs(s * (s + 2 * omega0) / (s + omega0) ** 2)
    np.testing.assert_allclose(err_f, expected, rtol=0.05)


def test_euler_observer_needs_omega0_dt_below_two_while_exact_does_not():
    with pytest.raises(ValueError, match="omega0"):
        LESO(omega0=250.0, alpha=1.0, dt=1e-2, method="euler")
    f0 = np.array([0.4, 0.4, 0.4])
    _, f_hat, *_ = _run_observer(lambda _t: f0, lambda tt: f0 * tt, omega0=250.0, h=1e-2, t_end=2.0)
    np.testing.assert_allclose(f_hat[-1], f0, atol=1e-9)
    _, f_hat, *_ = _run_observer(lambda _t: f0, lambda tt: f0 * tt, omega0=150.0, h=1e-2, t_end=2.0, method="euler")
    np.testing.assert_allclose(f_hat[-1], f0, atol=1e-6)


# -- reaching law ---------------------------------------------------------------------------------
def test_double_power_reaching_law_reaches_the_band_in_fixed_time():
    k1, k2, gamma, beta, d_max = 0.8, 0.8, 2.0, 0.6, 0.2
    s_min = (d_max / k2) ** (1 / beta)  # eq. 55: the band the disturbance leaves
    band = 1.2 * s_min
    # reaching-time bound: |s| > 1 under k1 s^γ − d, then |s| in (band, 1) under k2 s^β − d
    t1 = quad(lambda s: 1 / (k1 * s**gamma - d_max), 1, np.inf)[0]
    t2 = quad(lambda s: 1 / (k2 * s**beta - d_max), band, 1)[0]
    t_bound = t1 + t2
    s0 = np.array([-1e3, -20.0, -1.0, -0.5, 0.3, 2.0, 50.0, 1e3])
    h = 1e-4
    n = round(1.5 * t_bound / h)
    s = s0.copy()
    reached = np.full(s0.shape, np.inf)
    inside_after = np.ones(s0.shape, dtype=bool)
    for k in range(n):
        t = k * h
        s = s + h * (d_max * math.sin(3.0 * t) - double_power(s, k1, k2, gamma, beta))
        now = np.abs(s) <= band
        first = now & ~np.isfinite(reached)
        reached[first] = t + h
        inside_after &= now | ~np.isfinite(reached)
    assert np.all(reached <= t_bound), (reached, t_bound)
    assert np.all(inside_after)
    # fixed time: the reaching time hardly depends on |s0| (a linear law would need ln(|s0|/band)/k)
    assert reached.max() < 2.0 * reached[np.abs(s0) == 2.0].max()
    assert math.log(1e3 / band) / k2 > 2 * t_bound


# -- allocation -------------------------------------------------------------------------------------
def test_allocation_is_zeta_and_unallocate_is_its_left_inverse():
    g, p = Geometry(), RobotParams()
    u = RNG.normal(size=(20, 3))
    phi = RNG.uniform(-4, 4, size=20)
    tau = allocate(u, phi, g)
    np.testing.assert_allclose(tau, np.einsum("nij,nj->ni", dyn.zeta(phi, p), u), atol=1e-12)
    np.testing.assert_allclose(tau, np.einsum("nij,nj->ni", g.zeta(phi), u), atol=1e-12)
    np.testing.assert_allclose(unallocate(tau, phi, g), u, atol=1e-12)


def test_implied_alpha_matches_the_plant_and_is_what_docs_report():
    p = RobotParams().replace(viscous_friction=0.0, coulomb_friction=0.0)
    g = Geometry()
    alpha = implied_alpha(g, mass=p.mass, yaw_inertia=p.yaw_inertia, wheel_inertia=p.wheel_inertia)
    phi = 0.4
    for axis in range(3):
        u = np.zeros(3)
        u[axis] = 1.0
        qdd = dyn.accel(np.array([0.0, 0.0, phi]), np.zeros(3), allocate(u, np.array(phi), g), p)
        np.testing.assert_allclose(qdd, alpha * u, atol=1e-12)
    np.testing.assert_allclose(alpha, [4 / (0.075 * 44), 4 / (0.075 * 44), 1.44 / (0.075 * 7.44)], rtol=1e-12)


# -- the policy contract over all controllers ------------------------------------------------------
def _random_obs(n, scale=1.0, rng=RNG):
    obs = rng.normal(scale=scale, size=(n, 19)).astype(np.float32)
    obs[:, 15:19] = rng.uniform(-20, 20, size=(n, 4))
    return obs


def _sequence(n, steps=6, rng=None):
    rng = np.random.default_rng(3) if rng is None else rng
    return [_random_obs(n, rng=rng) for _ in range(steps)]


def test_paper_gains_follow_table_3():
    assert PAPER_GAINS["ipdsmc"]["lam"] == 3 and PAPER_GAINS["smc"]["lam"] == 3
    assert PAPER_GAINS["ipdsmc"]["k1"] == PAPER_GAINS["ipdsmc"]["k2"] == 0.8
    assert PAPER_GAINS["ipdsmc"]["beta"] == 0.6 and PAPER_GAINS["ipdsmc"]["gamma"] > 1
    for name in ("ipd", "ipdsmc"):
        assert PAPER_GAINS[name]["alpha"] == 1.2 and PAPER_GAINS[name]["omega0"] == 100
    assert set(CONTROLLERS) == set(PAPER_GAINS)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_output_is_finite_float32_and_within_limits(name):
    pol = make_policy(name, max_torque=7.5)
    for obs in _sequence(16) + [_random_obs(16, scale=1e3)]:
        act, state = pol.predict(obs)
        assert state is None
        assert act.shape == (16, 4) and act.dtype == np.float32
        assert np.all(np.isfinite(act)) and np.all(np.abs(act) <= 7.5)
    np.testing.assert_array_equal(pol.controller.components["tau"].astype(np.float32), act)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_deterministic_and_reset_restores(name):
    seq = _sequence(5)
    a, b = make_policy(name), make_policy(name)
    out_a = [a.predict(o)[0] for o in seq]
    out_b = [b.predict(o, deterministic=False)[0] for o in seq]
    np.testing.assert_array_equal(np.array(out_a), np.array(out_b))
    a.reset()
    np.testing.assert_array_equal(np.array([a.predict(o)[0] for o in seq]), np.array(out_a))
    # episode_start resets only the flagged rows
    flags = np.array([False, True, False, False, True])
    c = make_policy(name)
    for o in seq[:3]:
        c.predict(o)
    fresh = make_policy(name)
    for k, o in enumerate(seq):
        got = c.predict(o, episode_start=flags if k == 0 else None)[0]
        if k == 0:
            before = got
        ref = fresh.predict(o)[0]
        np.testing.assert_array_equal(got[flags], ref[flags])
    cont = make_policy(name)
    for o in seq[:3]:
        cont.predict(o)
    np.testing.assert_array_equal(before[~flags], cont.predict(seq[0])[0][~flags])


@pytest.mark.parametrize("name", CONTROLLERS)
def test_single_observation_and_fixed_batch_size(name):
    pol = make_policy(name)
    obs = _random_obs(1)[0]
    act, _ = pol.predict(obs, episode_start=np.array([True]))
    assert act.shape == (4,)
    with pytest.raises(ValueError, match="batch size"):
        pol.predict(_random_obs(3))
    pol.reset(batch_size=3)
    assert pol.predict(_random_obs(3))[0].shape == (3, 4)
    with pytest.raises(ValueError, match="obs"):
        pol.predict(np.zeros((3, 18), np.float32))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_components(name):
    pol = make_policy(name)
    pol.predict(_random_obs(4))
    comp = pol.controller.components
    assert comp["u"].shape == (4, 3) and comp["tau"].shape == (4, 4)
    if name in ("ipd", "ipdsmc"):
        assert comp["F_hat"].shape == (4, 3)
        np.testing.assert_allclose(comp["u_ipd"] + comp["u_switch"], comp["u"], atol=1e-12)
    if name == "ipd":
        assert not np.any(comp["u_switch"])
    if name == "smc":
        np.testing.assert_allclose(comp["u_eq"] + comp["u_switch"], comp["u"], atol=1e-12)


@pytest.mark.parametrize("name,gain,value,match", [
    ("ipdsmc", "gamma", 1.0, r"gamma.*\(1, inf\)"), ("ipdsmc", "beta", 1.0, r"beta.*\(0, 1\)"),
    ("ipdsmc", "beta", 0.0, "beta"), ("ipd", "kp", -1.0, r"kp.*\(0, inf\)"), ("ipd", "omega0", math.nan, "omega0"),
    ("ipdsmc", "k1", [1.0, -1.0, 1.0], "k1"), ("smc", "boundary_layer", -0.1, r"boundary_layer.*\[0, inf\)"),
    ("computed_torque", "kd", math.inf, "kd"), ("ipd", "alpha", [1.0, 2.0], "alpha"),
    ("ipd", "lam", 3.0, "unknown parameter.*lam"), ("smc", "omega0", 100.0, "unknown parameter.*omega0"),
])
def test_bad_gains_raise_value_error_naming_them(name, gain, value, match):
    with pytest.raises(ValueError, match=match):
        make_policy(name, **{gain: value})


def test_other_bad_arguments():
    with pytest.raises(ValueError, match="unknown controller"):
        make_policy("pid")
    with pytest.raises(ValueError, match="dt"):
        make_policy("ipd", dt=0.0)
    with pytest.raises(ValueError, match="max_torque"):
        make_policy("smc", max_torque=-1.0)
    with pytest.raises(ValueError, match="robots"):
        make_policy("ipd", kp=np.full((3, 3), 9.0), omega0=np.full((2, 3), 100.0))
    with pytest.raises(ValueError, match="geometry"):
        make_policy("smc", geometry=Geometry())
    with pytest.raises(ValueError, match="half_width"):
        Geometry(half_width=0.0)


def test_per_robot_gains_equal_separate_controllers():
    seq = _sequence(2)
    both = make_policy("ipdsmc", omega0=np.array([[100.0] * 3, [30.0] * 3]), k2=np.array([[0.8] * 3, [2.0] * 3]))
    one = make_policy("ipdsmc", omega0=100.0, k2=0.8)
    two = make_policy("ipdsmc", omega0=30.0, k2=2.0)
    for o in seq:
        got = both.predict(o)[0]
        np.testing.assert_allclose(got[0], one.predict(o[:1])[0][0], rtol=1e-6)
        np.testing.assert_allclose(got[1], two.predict(o[1:])[0][0], rtol=1e-6)


def test_observer_is_fed_the_applied_control():
    """The LESO gets ζ⁺(φ_prev)·τ_prev from the observation (after any clipping), not its own command."""
    ctrl = IPD(kp=9.0, kd=6.0, omega0=100.0, alpha=1.2)
    ref = LESO(omega0=100.0, alpha=1.2, dt=1e-3)
    obs = _random_obs(2)
    obs[:, 15:19] = 0.0
    tau = ctrl(obs)
    ref.update(obs[:, 3:6].astype(np.float64), np.zeros((2, 3)))
    obs2 = _random_obs(2)
    obs2[:, 15:19] = np.clip(tau, -0.5, 0.5)  # what a weaker actuator applied
    ctrl(obs2)
    ref.update(obs2[:, 3:6].astype(np.float64),
               unallocate(obs2[:, 15:19].astype(np.float64), obs[:, 2].astype(np.float64), Geometry()))
    np.testing.assert_allclose(ctrl.components["F_hat"], ref.F_hat, rtol=1e-12)


def test_observer_estimates_the_true_lumped_term_under_saturation():
    """With a 1.5 N·m actuator the LESO's F̂ still matches q̈ − α u_applied (fed the applied control)."""
    lim, alpha = 1.5, 1.2
    r = rollout(make_policy("ipd"), seeds=[0], duration=2.0, dtype=np.float64,
                env_kwargs={"preset": "ideal", "reference": "circle", "params": RobotParams(max_torque=lim)},
                options={"initial_state": [0.3, 0.6, 0.3]}, record=("state", "tau", "qdd"))
    st, tau, qdd = r["state"][:, 0], r["tau"][:, 0], r["qdd"][:, 0]
    phi_alloc = np.concatenate([[0.3], st[:-1, 2]])
    f_true = qdd - alpha * unallocate(tau, phi_alloc, Geometry())
    dev = np.abs(r.components["F_hat"][1:, 0] - f_true[:-1])
    sat = (np.abs(tau[:-1]) >= lim - 1e-9).any(axis=1)
    sat[:100] = False
    assert sat.mean() > 0.3  # the test is about saturated periods
    # measured: median 0.003; fed the commanded control instead it is about 0.4
    assert np.all(np.median(dev[sat], axis=0) < 0.02)


# -- closed loop on the nominal plant --------------------------------------------------------------
@pytest.mark.parametrize("name", CONTROLLERS)
def test_each_controller_tracks_the_circle_on_the_nominal_plant(name):
    r = rollout(make_policy(name), seeds=[0], env_kwargs={"preset": "ideal", "reference": "circle"},
                duration=8.0)
    e = np.abs(r["error"][:, 0].astype(np.float64))
    assert not r.diverged[0]
    # measured (mm, mrad): start-up peak <= 21, after 4 s <= 1.8 (iPD), 0.9 (iPDSMC), 0.13 (SMC), 0.1 (CT)
    assert e.max() < 0.03
    assert e[r.t >= 4.0].max() < 3e-3


def test_sb3_evaluate_policy_drives_a_scripted_policy():
    evaluation = pytest.importorskip("stable_baselines3.common.evaluation")
    vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
    env = vec_env.DummyVecEnv([lambda: gym.make("MecanumTrack-v0", preset="ideal", reference="circle", duration=1.0)
                               for _ in range(2)])
    pol = make_policy("ipdsmc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "not wrapped with a Monitor"
        mean, _std = evaluation.evaluate_policy(pol, env, n_eval_episodes=2, deterministic=True)
    # measured −28.8 (the start-up transient, ~20 mm); torque-free the robot would score about −480
    assert math.isfinite(mean) and -60.0 < mean < 0.0
    assert isinstance(pol, ControllerPolicy)


@pytest.mark.parametrize("name", ["ipdsmc", "smc"])
def test_rollout_is_bit_identical_to_single_envs_stepped_by_predict(name):
    """A rollout (one vector-env batch) records exactly what N single envs give under the same policy."""
    seeds, kw = [11, 12, 13], {"preset": "realistic", "duration": 0.06}
    ro = rollout(make_policy(name), seeds=seeds, env_kwargs=kw, record=("state", "tau"), dtype=np.float64,
                 record_components=False)
    for j, seed in enumerate(seeds):
        env, policy = gym.make("MecanumTrack-v0", **kw), make_policy(name)
        obs, _ = env.reset(seed=seed)
        for k in range(ro.length[j]):
            action, _ = policy.predict(obs)
            obs, _, term, trunc, info = env.step(action)
            np.testing.assert_array_equal(info["state"], ro["state"][k, j])
            np.testing.assert_array_equal(info["tau_applied"], ro["tau"][k, j])
            if term or trunc:
                break


# -- the compiled kernels: one implementation, equal to the numpy laws they replaced ------------------
def _numpy_reference(name, gains, *, h=H, lever=0.6, max_torque=20.0, model=None):
    """The control laws as numpy code (as they were before they became kernels): a step function obs -> τ."""
    from mecanum_env.kinematics import wrap_angle

    g = {k: np.asarray(v, dtype=np.float64) for k, v in gains.items()}
    st = {}

    def step(obs):
        o = np.asarray(obs, dtype=np.float64)
        q, qd, qr, qdr, qddr, tp = o[:, :3], o[:, 3:6], o[:, 6:9], o[:, 9:12], o[:, 12:15], o[:, 15:19]
        e = qr - q
        e[:, 2] = wrap_angle(e[:, 2])
        ed = qdr - qd
        if name == "smc":
            s = ed + g["lam"] * e
            pb = g["boundary_layer"]
            sat = np.where(pb > 0, np.clip(s / np.where(pb > 0, pb, 1.0), -1.0, 1.0), np.sign(s))
            tau = dyn.inverse_dynamics(q, qd, qddr + g["lam"] * ed + g["k"] * sat, model)
            return np.clip(tau, -max_torque, max_torque)
        alpha = g["alpha"]
        z = np.exp(-g["omega0"] * h)
        l1, l2 = 1.0 - z * z, (1.0 - z) ** 2 / h
        if not st:
            st.update(x1=qd.copy(), f=np.zeros_like(qd))
        else:
            t1, t2, t3, t4 = tp.T
            bx, by = 0.25 * (t1 - t2 + t3 - t4), 0.25 * (t1 + t2 + t3 + t4)
            c, s_ = np.cos(st["phi"]), np.sin(st["phi"])
            u_prev = np.stack([c * bx - s_ * by, s_ * bx + c * by, 0.25 * (t1 - t2 - t3 + t4) / lever], -1)
            x1_bar = st["x1"] + h * (st["f"] + alpha * u_prev)
            innov = qd - x1_bar
            st.update(x1=x1_bar + l1 * innov, f=st["f"] + l2 * innov)
        f = st["f"]
        if name == "ipd":
            u = (g["kp"] * e + g["kd"] * ed + qddr - f) / alpha
        else:
            s = ed + g["lam"] * e
            a = np.abs(s)
            u = (qddr + g["lam"] * ed - f) / alpha + np.sign(s) * (g["k1"] * a ** g["gamma"] + g["k2"] * a ** g["beta"]) / alpha
        st["phi"] = q[:, 2].copy()
        c, s_ = np.cos(q[:, 2]), np.sin(q[:, 2])
        bx, by, lw = c * u[:, 0] + s_ * u[:, 1], -s_ * u[:, 0] + c * u[:, 1], lever * u[:, 2]
        tau = np.stack([bx + by + lw, -bx + by - lw, bx + by - lw, -bx + by + lw], -1)
        return np.clip(tau, -max_torque, max_torque)
    return step


def _fused(name, ctrl):
    """The closed loop's controller written as a direct loop over the library's kernels."""
    from baselines.allocation import allocate_rows, unallocate_rows
    from baselines.controllers import ipd_law, ipdsmc_law
    from baselines.model_based import smc_law
    from baselines.observer import gain_rows, leso_step

    kg = ctrl.kernel_gains()
    if name == "smc":
        def step(obs):
            o = np.ascontiguousarray(obs, dtype=np.float64)
            u_eq, u_sw, u, s = (np.empty((o.shape[0], 3)) for _ in range(4))
            smc_law(o, *kg, u_eq, u_sw, u, s)
            return np.clip(ctrl.inverse(o[:, :3], o[:, 3:6], u), -ctrl.max_torque, ctrl.max_torque)
        return step
    l1, l2 = leso_gains(ctrl.omega0, ctrl.dt)
    l1, l2, alpha = gain_rows(l1, 3), gain_rows(l2, 3), gain_rows(ctrl.alpha, 3)
    st = {}

    def step(obs):
        o = np.ascontiguousarray(obs, dtype=np.float64)
        n = o.shape[0]
        if not st:
            st.update(x1=np.zeros((n, 3)), f=np.zeros((n, 3)), y=np.zeros((n, 3)), fresh=np.ones(n, bool),
                      phi=np.zeros(n))
        u_prev, u = np.empty((n, 3)), np.empty((n, 3))
        unallocate_rows(np.ascontiguousarray(o[:, 15:19]), st["phi"], 0.6, u_prev)
        leso_step(np.ascontiguousarray(o[:, 3:6]), u_prev, st["x1"], st["f"], st["y"], st["fresh"], l1, l2, alpha,
                  ctrl.dt, True)
        if name == "ipd":
            ipd_law(o, st["f"], *kg, u)
        else:
            ipdsmc_law(o, st["f"], *kg, u, np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)))
        st["phi"] = o[:, 2].copy()
        tau = np.empty((n, 4))
        allocate_rows(u, st["phi"], 0.6, tau)
        return np.clip(tau, -ctrl.max_torque, ctrl.max_torque)
    return step


_PER_ROBOT = {"ipd": {"kp": [[9.0] * 3, [16.0, 9.0, 4.0], [9.0] * 3, [25.0] * 3]},
              "ipdsmc": {"k2": [[0.8] * 3, [2.0, 0.8, 0.5], [0.8] * 3, [1.5] * 3], "gamma": [1.5, 2.0, 2.5]},
              "smc": {"boundary_layer": [0.0, 0.05, 0.0]}}


@pytest.mark.parametrize("name", ["ipd", "ipdsmc", "smc"])
def test_predict_equals_a_fused_kernel_loop_and_the_numpy_laws(name):
    """On a realistic closed loop (4 robots, per-robot gains): ``predict`` step by step gives exactly the
    torques of a loop calling the kernels directly, and agrees with the numpy laws to 1e-12."""
    env = gym.make_vec("MecanumTrack-v0", num_envs=4, vectorization_mode="vector_entry_point", preset="realistic",
                       duration=5.0)
    pol = make_policy(name, max_torque=env.unwrapped.max_torque, **_PER_ROBOT[name])
    gains = {**PAPER_GAINS[name], **_PER_ROBOT[name]}
    fused = _fused(name, pol.controller)
    ref = _numpy_reference(name, gains, max_torque=env.unwrapped.max_torque, model=RobotParams())
    obs, _ = env.reset(seed=3)
    worst = 0.0
    for _ in range(300):
        act, _ = pol.predict(obs)
        tau = pol.controller.components["tau"]
        want = fused(obs)
        assert np.array_equal(tau, want) and np.array_equal(act, want.astype(np.float32))
        r = ref(obs)
        worst = max(worst, float(np.max(np.abs(tau - r) / np.maximum(np.abs(r), 1.0))))
        obs = env.step(act)[0]
    assert worst <= 1e-12
    env.close()


def test_kinematics_equal_their_old_definitions_and_the_compiled_twins():
    from baselines.controllers import wrap_heading
    from mecanum_env import kinematics

    assert dyn.wheel_jacobian is kinematics.wheel_jacobian and dyn.wrap_angle is kinematics.wrap_angle
    lev = 0.55
    assert np.array_equal(kinematics.wheel_jacobian(lev),
                          np.array([[1.0, 1.0, lev], [-1.0, 1.0, -lev], [1.0, 1.0, -lev], [-1.0, 1.0, lev]]))
    a = np.concatenate([RNG.uniform(-50.0, 50.0, 2000), [math.pi, -math.pi, 0.0, np.nextafter(-math.pi, -4.0),
                                                          3 * math.pi, -3 * math.pi, 1e-300]])
    old = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    old = np.where(old >= np.pi, old - 2.0 * np.pi, old)
    w = kinematics.wrap_angle(a)
    assert np.array_equal(w, old) and np.all((w >= -math.pi) & (w < math.pi))
    assert np.array_equal(np.array([wrap_heading(x) for x in a]), w)
    # the compiled allocation is ζ(φ) = J R(φ)ᵀ of the kinematics' J, and unallocate its left inverse
    phi, u = RNG.uniform(-4, 4, 50), RNG.normal(size=(50, 3))
    geo = Geometry(half_width=0.25, half_length=0.3)
    c, s = np.cos(phi), np.sin(phi)
    body = np.stack([c * u[:, 0] + s * u[:, 1], -s * u[:, 0] + c * u[:, 1], u[:, 2]], -1)
    np.testing.assert_allclose(allocate(u, phi, geo), body @ kinematics.wheel_jacobian(geo.lever).T, rtol=1e-14,
                               atol=1e-14)
    np.testing.assert_allclose(unallocate(allocate(u, phi, geo), phi, geo), u, rtol=1e-13, atol=1e-14)
    x = RNG.normal(size=200)
    np.testing.assert_allclose(double_power(x, 0.8, 0.5, 2.0, 0.6),
                               np.sign(x) * (0.8 * np.abs(x) ** 2.0 + 0.5 * np.abs(x) ** 0.6), rtol=1e-15, atol=0)


def test_model_inverse_of_one_model_per_robot_equals_each_model_alone():
    """ModelInverse over robots with their own models (two sharing one) gives, row by row, each model's own
    inverse dynamics, and those torques make that model accelerate as commanded."""
    from baselines.model_based import ModelInverse
    from mecanum_env.dynamics import accel, inverse_dynamics

    models = [RobotParams(), RobotParams(mass=12.0, coulomb_friction=(0.1, 0.2, 0.3, 0.4)), RobotParams()]
    q, qd, qdd = RNG.uniform(-2, 2, (3, 3)), RNG.uniform(-1, 1, (3, 3)), RNG.uniform(-3, 3, (3, 3))
    tau = ModelInverse(models)(q, qd, qdd)
    packed = ModelInverse(np.stack([m.to_array() for m in models]))(q, qd, qdd)
    np.testing.assert_array_equal(tau, packed)
    for i, m in enumerate(models):
        np.testing.assert_array_equal(tau[i], inverse_dynamics(q[i], qd[i], qdd[i], m))
        np.testing.assert_allclose(accel(q[i], qd[i], tau[i], m), qdd[i], atol=1e-12)
    with pytest.raises(ValueError, match="3 robots"):
        ModelInverse(models)(q[:2], qd[:2], qdd[:2])


def test_each_kernel_is_compiled_for_one_signature():
    """Single and batched, float32 and read-only observations, shared and per-robot gains: one compiled signature
    per kernel (each extra one would cost a compilation on a cold cache)."""
    from baselines import allocation, controllers, model_based, observer

    per_robot = {"ipd": {"kp": np.full((2, 3), 9.0)}, "ipdsmc": {"lam": np.full((2, 3), 3.0)},
                 "smc": {"k": np.full((2, 3), 1.0)}}
    read_only = np.zeros(19)
    read_only.flags.writeable = False
    for name in ("ipd", "ipdsmc", "smc"):
        for obs in (np.zeros(19, np.float32), read_only):
            make_policy(name).predict(obs)
        make_policy(name, **per_robot[name]).predict(np.zeros((2, 19), np.float32))
    allocate(np.ones(3), 0.3, Geometry())
    unallocate(np.ones((2, 5, 4), np.float32), np.zeros((2, 5)), Geometry())
    leso = LESO(omega0=50.0, alpha=1.0, dt=1e-3, width=1, method="euler")
    leso.update(np.ones((3, 1), np.float32), np.zeros((3, 1)))
    y = np.ones((3, 1))
    y.flags.writeable = False
    leso.update(y, y)
    double_power(0.3, np.ones(3), 2, 2, 0.5)
    make_policy("smc", model=[RobotParams(), RobotParams(mass=12.0)]).predict(np.zeros((2, 19), np.float32))
    make_policy("computed_torque").predict(read_only)
    kernels = (allocation.allocate_rows, allocation.unallocate_rows, observer.leso_step, controllers.ipd_law,
               controllers.ipdsmc_law, controllers.ipd_step, controllers.ipdsmc_step, model_based.smc_law, inverse_rows)
    # at most one each: the laws inside the one-call steps are not even loaded when the steps come from the cache
    counts = {k.__name__: len(k.signatures) for k in kernels}
    assert max(counts.values()) <= 1, counts
    assert len(controllers.ipd_step.signatures) == len(controllers.ipdsmc_step.signatures) == 1



BAD_PREDICT = [
    ("huge", lambda o: np.full_like(o, 1e308), None, "observation"),  # finite, but NaN torques before
    ("nan", lambda o: np.where(np.arange(o.size).reshape(o.shape) == 3, np.nan, o), None, "observation"),
    ("complex", lambda o: o.astype(complex), None, "observation"),
    ("bool", lambda o: o > 0, None, "observation"),
    ("str", lambda o: o.astype(str), None, "observation"),
    ("shape", lambda o: o[:, :5], None, "observation"),
    ("ragged", lambda o: [list(o[0]), list(o[1, :18]), list(o[2])], None, "observation"),  # numpy's message named none
    ("episode_start-yes", lambda o: o, "yes", "episode_start"),
    ("episode_start-short", lambda o: o, np.ones(2, bool), "episode_start"),
]


@pytest.mark.parametrize("name", ["ipd", "smc", "ipdsmc", "computed_torque"])
@pytest.mark.parametrize("case", BAD_PREDICT, ids=[c[0] for c in BAD_PREDICT])
def test_a_rejected_predict_changes_no_state(name, case):
    """A rejected call is one ValueError naming the argument; the controller then goes on exactly like
    an untouched twin (no row reset, no batch size fixed by a rejected first call)."""
    _, transform, episode_start, param = case
    rng = np.random.default_rng(0)
    obs = [rng.normal(size=(3, 19)) for _ in range(4)]
    a, b = make_policy(name), make_policy(name)
    with pytest.raises(ValueError, match=param) as exc:  # a first call: fixes nothing
        a.predict(transform(obs[0]), episode_start=episode_start)
    assert "\n" not in str(exc.value) and a.controller.batch_size is None
    for o in obs[:2]:
        np.testing.assert_array_equal(a.predict(o)[0], b.predict(o)[0])
    with pytest.raises(ValueError, match=param):  # a later call: resets nothing
        a.predict(transform(obs[2]), episode_start=np.array([True, False, False]) if episode_start is None else episode_start)
    for o in obs[2:]:
        np.testing.assert_array_equal(a.predict(o)[0], b.predict(o)[0])


def test_numpy_numbers_are_numbers_for_make_policy():
    p = make_policy("ipd", dt=np.float64(1e-3), max_torque=np.int64(20))
    q = make_policy("ipd")
    o = np.random.default_rng(1).normal(size=(2, 19))
    np.testing.assert_array_equal(p.predict(o)[0], q.predict(o)[0])
    with pytest.raises(ValueError, match="must hold 2 rows"):  # another batch size: refused, nothing changed
        p.predict(o[:1])
    np.testing.assert_array_equal(p.predict(o)[0], q.predict(o)[0])
