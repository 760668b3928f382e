"""Physics invariants of the plant: kinematics, wheel patterns, energy, symmetry, integration."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mecanum_env import RobotParams
from mecanum_env import disturbances as dist
from mecanum_env.vmath import BLOCK
from mecanum_env import dynamics as dyn
from mecanum_env import references as refs
from mecanum_env.integrator import rk4_step, simulate

P0 = RobotParams()
P_NOFRIC = P0.replace(viscous_friction=0.0, coulomb_friction=0.0)
RNG = np.random.default_rng(1234)


def _random_states(n, rng=RNG):
    q = rng.uniform(-2, 2, (n, 3))
    qd = rng.uniform(-1, 1, (n, 3))
    tau = rng.uniform(-5, 5, (n, 4))
    return q, qd, tau


def test_pseudo_inverses_and_kinematic_round_trip():
    J, Jp = dyn.jacobian(P0), dyn.jacobian_pinv(P0)
    np.testing.assert_allclose(Jp @ J, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(Jp, np.linalg.pinv(J), atol=1e-14)
    q, qd, _ = _random_states(50)
    np.testing.assert_allclose(dyn.zeta_pinv(q[:, 2], P0) @ dyn.zeta(q[:, 2], P0), np.broadcast_to(np.eye(3), (50, 3, 3)),
                               atol=1e-13)
    th = dyn.wheel_speeds(q, qd, P0)
    np.testing.assert_allclose(dyn.body_velocity_from_wheels(q[:, 2], th, P0), qd, atol=1e-13)


def test_zeta_matches_paper_eq16_with_phi_a():
    phi = 0.37
    pa = phi + math.pi / 4
    c, s, lev = math.sqrt(2) * math.cos(pa), math.sqrt(2) * math.sin(pa), P0.lever
    paper = np.array([[c, s, lev], [-s, c, -lev], [c, s, -lev], [-s, c, lev]])
    np.testing.assert_allclose(dyn.zeta(phi, P0), paper, atol=1e-14)
    h = 1e-6
    fd = (dyn.zeta(phi + h, P0) - dyn.zeta(phi - h, P0)) / (2 * h)
    np.testing.assert_allclose(dyn.zeta_dot(phi, 1.0, P0), fd, atol=1e-8)


@pytest.mark.parametrize("pattern,axis", [((1, 1, 1, 1), 1), ((1, -1, 1, -1), 0), ((1, -1, -1, 1), 2)])
def test_wheel_patterns_move_like_a_mecanum_robot(pattern, axis):
    """All wheels forward drive along the body's +y, the diagonal pattern strafes +x, the side pattern spins +φ."""
    acc = dyn.accel(np.zeros(3), np.zeros(3), np.array(pattern, float), P_NOFRIC)
    assert acc[axis] > 0
    np.testing.assert_allclose(np.delete(acc, axis), 0.0, atol=1e-12)
    # rotated body: forward is the body's y axis, so at φ = π/2 "forward" is inertial −x
    acc_r = dyn.accel(np.array([0.0, 0.0, math.pi / 2]), np.zeros(3), np.array(pattern, float), P_NOFRIC)
    expected = {0: np.array([0, acc[0], 0]), 1: np.array([-acc[1], 0, 0]), 2: acc}[axis]
    np.testing.assert_allclose(acc_r, expected, atol=1e-12)


def test_static_values():
    acc = dyn.accel(np.zeros(3), np.zeros(3), np.ones(4), P_NOFRIC)
    assert acc[1] == pytest.approx(4 / P0.wheel_radius / P0.effective_mass)
    acc = dyn.accel(np.zeros(3), np.zeros(3), np.array([1.0, -1, -1, 1]), P_NOFRIC)
    assert acc[2] == pytest.approx(4 * P0.lever / P0.wheel_radius / P0.effective_yaw_inertia)


def test_wheel_mass_matrix_is_the_kinetic_energy_metric():
    M = dyn.wheel_mass_matrix(P0)
    q, qd, _ = _random_states(20)
    th = dyn.wheel_speeds(q, qd, P0)
    np.testing.assert_allclose(0.5 * np.einsum("ni,ij,nj->n", th, M, th), dyn.kinetic_energy(q, qd, P0), rtol=1e-12)
    n = np.array([1.0, 1, -1, -1])  # the one wheel-speed pattern the rollers cannot produce
    np.testing.assert_allclose(dyn.zeta(0.3, P0).T @ n, 0.0, atol=1e-14)
    np.testing.assert_allclose(M @ n, P0.wheel_inertia * n, atol=1e-14)


def _mq(p):
    return np.diag([p.effective_mass, p.effective_mass, p.effective_yaw_inertia])


def test_power_balance_instantaneous():
    q, qd, tau = _random_states(200)
    th = dyn.wheel_speeds(q, qd, P0)
    # without friction dT/dt = q̇ᵀ M_q q̈ equals the motor power exactly
    dT = np.einsum("ni,ij,nj->n", qd, _mq(P_NOFRIC), dyn.accel(q, qd, tau, P_NOFRIC))
    np.testing.assert_allclose(dT, np.sum(tau * th, axis=1), rtol=1e-10, atol=1e-10)
    # with friction, friction only removes energy
    dT_f = np.einsum("ni,ij,nj->n", qd, _mq(P0), dyn.accel(q, qd, tau, P0))
    assert np.all(dT_f - np.sum(tau * th, axis=1) <= 1e-10)


def test_power_balance_integrated():
    """T(t) − T(0) = ∫ τ·θ̇ dt over an RK4 rollout without friction, to integration accuracy."""
    dt, n = 1e-3, 2000
    t = np.arange(n) * dt
    tau = np.stack([np.sin(3 * t), np.cos(2 * t), 2 * np.sin(t + 1), -np.cos(5 * t)], -1)
    s = simulate(np.array([0, 0, 0.2, 0.3, -0.1, 0.5]), tau, P_NOFRIC, dt, substeps=2)
    T = dyn.kinetic_energy(s[:, :3], s[:, 3:], P_NOFRIC)
    th = dyn.wheel_speeds(s[:, :3], s[:, 3:], P_NOFRIC)
    # torque is held over each period: trapezoid of the power with that period's torque
    work = np.sum(0.5 * dt * (np.sum(tau * th[:-1], 1) + np.sum(tau * th[1:], 1)))
    assert abs((T[-1] - T[0]) - work) < 1e-6 * max(1.0, abs(work))
    # with friction energy falls under zero torque
    s = simulate(np.array([0, 0, 0.2, 0.3, -0.1, 0.5]), np.zeros((500, 4)), P0, dt)
    T = dyn.kinetic_energy(s[:, :3], s[:, 3:], P0)
    assert np.all(np.diff(T) <= 1e-12)


def test_rotating_the_world_rotates_the_trajectory():
    alpha = 0.9
    c, s_ = math.cos(alpha), math.sin(alpha)
    rot = np.array([[c, -s_], [s_, c]])
    s0 = np.array([0.4, -0.2, 0.1, 0.3, 0.1, -0.4])
    s0r = s0.copy()
    s0r[:2] = rot @ s0[:2]
    s0r[3:5] = rot @ s0[3:5]
    s0r[2] += alpha
    t = np.arange(1500) * 1e-3
    tau = np.stack([np.sin(3 * t), np.cos(2 * t), 2 * np.sin(t + 1), -np.cos(5 * t)], -1)
    a = simulate(s0, tau, P0, 1e-3)
    b = simulate(s0r, tau, P0, 1e-3)
    np.testing.assert_allclose(b[:, :2], a[:, :2] @ rot.T, atol=1e-10)
    np.testing.assert_allclose(b[:, 3:5], a[:, 3:5] @ rot.T, atol=1e-10)
    np.testing.assert_allclose(b[:, 2], a[:, 2] + alpha, atol=1e-10)
    np.testing.assert_allclose(b[:, 5], a[:, 5], atol=1e-10)


def _body_frame_rhs(p, tau_fn):
    """An independent derivation: Newton-Euler in the body frame (with the rotating-frame terms)."""
    J = dyn.jacobian(p)
    Mb = np.diag([p.mass, p.mass, p.yaw_inertia])
    Mw = p.wheel_inertia / p.wheel_radius**2 * (J.T @ J)
    A = Mb + Mw

    def rhs(t, s):
        phi, v = s[2], s[3:]  # v = body-frame (vx, vy, ω)
        th = J @ v / p.wheel_radius
        fr = p.viscous_friction * th + np.array(p.coulomb_friction) * p.wheel_radius * th / np.sqrt(th**2 + p.coulomb_speed**2)
        gen = J.T @ (tau_fn(t) - fr) / p.wheel_radius
        cor = Mb @ np.array([-v[2] * v[1], v[2] * v[0], 0.0])
        vdot = np.linalg.solve(A, gen - cor)
        c, s_ = math.cos(phi), math.sin(phi)
        return np.concatenate([[c * v[0] - s_ * v[1], s_ * v[0] + c * v[1], v[2]], vdot])

    return rhs


def _to_inertial(s):
    c, s_ = np.cos(s[..., 2]), np.sin(s[..., 2])
    vx, vy = s[..., 3], s[..., 4]
    return np.stack([s[..., 0], s[..., 1], s[..., 2], c * vx - s_ * vy, s_ * vx + c * vy, s[..., 5]], -1)


def test_matches_independent_body_frame_model_with_solve_ivp():
    dt, n = 1e-3, 1000
    tau_seq = np.stack([np.full(n, 2.0), np.full(n, -1.0), np.full(n, 1.5), np.full(n, 0.5)], -1)
    s0_body = np.array([0.0, 0.0, 0.3, 0.2, 0.4, 0.6])
    ours = simulate(_to_inertial(s0_body), tau_seq, P0, dt, substeps=4)
    sol = solve_ivp(_body_frame_rhs(P0, lambda t: tau_seq[0]), (0, n * dt), s0_body, method="DOP853",
                    rtol=1e-11, atol=1e-12, t_eval=np.arange(n + 1) * dt)
    np.testing.assert_allclose(ours, _to_inertial(sol.y.T), atol=1e-8)


def test_rk4_matches_solve_ivp_and_converges_at_fourth_order():
    p = P0.replace(coulomb_friction=0.0)  # smooth right-hand side
    d = dist.paper(amplitude=2.0, omega=3.0)
    s0 = np.array([0.1, 0.2, 0.3, 0.5, -0.4, 1.0])
    tau = np.array([1.0, -2.0, 0.5, 1.5])
    T = 2.0

    def rhs(t, s):
        return np.concatenate([s[3:], dyn.accel(s[:3], s[3:], tau + dist.evaluate(d, t), p)])

    exact = solve_ivp(rhs, (0, T), s0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    errs = []
    for h in (0.04, 0.02, 0.01):
        s = s0.copy()
        for k in range(int(round(T / h))):
            s = rk4_step(s, tau, p, h, t=k * h, disturbance=d)
        errs.append(np.max(np.abs(s - exact)))
    assert errs[-1] < 1e-7
    for coarse, fine in zip(errs, errs[1:]):
        assert 12.0 < coarse / fine < 20.0, errs
    # substeps are the same as a finer step
    a = rk4_step(s0, tau, p, 0.02, substeps=2, disturbance=d)
    b = rk4_step(rk4_step(s0, tau, p, 0.01, disturbance=d), tau, p, 0.01, t=0.01, disturbance=d)
    np.testing.assert_allclose(a, b, atol=1e-14)


def test_accel_broadcasts_over_leading_axes():
    q = np.zeros((2, 5, 3))
    out = dyn.accel(q, np.zeros(3), np.ones(4), P0)
    assert out.shape == (2, 5, 3)
    pa = np.stack([P0.to_array(), P0.replace(mass=80.0).to_array()])
    out = dyn.accel(np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 4)), pa)
    assert out[0, 1] > out[1, 1] > 0
    with pytest.raises(ValueError, match="tau"):
        dyn.accel(np.zeros(3), np.zeros(3), np.ones(3), P0)


def test_params_validation():
    with pytest.raises(ValueError, match="mass"):
        RobotParams(mass=-1.0)
    with pytest.raises(ValueError, match="coulomb_friction"):
        RobotParams(coulomb_friction=(1.0, 1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="unknown"):
        P0.replace(masss=3.0)
    assert RobotParams.from_array(P0.to_array()) == P0


@pytest.mark.parametrize("name", refs.REFERENCES)
def test_reference_derivatives_are_analytic(name):
    row = refs.make_reference(name, np.random.default_rng(3))
    t = np.linspace(0.3, 25.0, 40)
    t = t[np.abs(t - 10.0) > 1e-3]  # the step's kink
    h = 1e-5
    v = refs.evaluate(row, t)
    vp, vm = refs.evaluate(row, t + h), refs.evaluate(row, t - h)
    np.testing.assert_allclose(v[:, 1], (vp[:, 0] - vm[:, 0]) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(v[:, 2], (vp[:, 1] - vm[:, 1]) / (2 * h), atol=1e-7)


def test_paper_references_and_disturbance():
    s = refs.evaluate(refs.step(), np.array([5.0, 15.0]))
    np.testing.assert_allclose(s[0, 0], [0.0, 0.5, 0.0])
    np.testing.assert_allclose(s[1, 0], [0.5, 1.0, 0.0])
    np.testing.assert_allclose(s[1, 1], [0.1, 0.0, 0.0])
    t = 1.7
    c = refs.evaluate(refs.circle(), t)
    np.testing.assert_allclose(c[0], [0.6 * math.sin(0.2 * t), 0.6 * math.cos(0.2 * t), 0.6 * math.sin(0.2 * t)])
    np.testing.assert_allclose(dist.evaluate(dist.paper(), t),
                               0.5 * np.array([math.sin(2 * t), math.cos(2 * t), math.sin(2 * t), math.cos(2 * t)]),
                               atol=1e-15)
    d = dist.impulse([1.0, 2, 3, 4], start=1.0, duration=0.1, base=dist.step_load(0.5, start=2.0))
    np.testing.assert_allclose(dist.evaluate(d, np.array([0.5, 1.05, 1.5, 2.5]))[:, 0], [0.0, 1.0, 0.0, 0.5])


def test_inverse_dynamics_inverts_accel():
    q, qd, _ = _random_states(100)
    qdd = RNG.uniform(-2, 2, (100, 3))
    tau = dyn.inverse_dynamics(q, qd, qdd, P0)
    np.testing.assert_allclose(dyn.accel(q, qd, tau, P0), qdd, atol=1e-10)


def test_compiled_elementary_functions_are_accurate():
    """The kernels' vectorisable sin/cos and log (mecanum_env.vmath) agree with the C library to 2 ulp."""
    import numba as nb

    from mecanum_env.vmath import SIN_COS_MAX, log_pos, sin_cos

    @nb.njit
    def run(x, s, c, y, lg):
        for i in range(x.shape[0]):
            s[i], c[i] = sin_cos(x[i])
        for i in range(y.shape[0]):
            lg[i] = log_pos(y[i])

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-10, 10, 20000), rng.uniform(-SIN_COS_MAX, SIN_COS_MAX, 20000),
                        np.arange(-16, 17) * np.pi / 4, [0.0, -0.0]])
    y = np.concatenate([rng.uniform(0, 1, 20000), 2.0 ** -rng.uniform(0, 60, 20000), 1 - rng.uniform(0, 1e-9, 100),
                        [1.0, 0.5, 2.0**-53]])
    s, c, lg = np.empty_like(x), np.empty_like(x), np.empty_like(y)
    run(x, s, c, y, lg)
    for got, ref in ((s, np.sin(x)), (c, np.cos(x)), (lg, np.log(y))):
        ulp = np.spacing(np.maximum(np.abs(ref), 1e-300))
        assert np.all(np.abs(got - ref) <= 2 * np.maximum(ulp, 1e-16))


def test_disturbance_block_equals_point_evaluation():
    """dist_block (vectorised, what the step uses) gives dist_point's bits for every robot and wheel."""
    from mecanum_env import disturbances as dist

    rng = np.random.default_rng(1)
    rows = np.stack([dist.paper(), dist.none(),
                     dist.impulse([1, -2, 3, -4], start=0.5, base=dist.step_load(0.3, start=0.2, base=dist.sinusoidal(
                         rng.uniform(0, 1, 4), rng.uniform(0.5, 5, 4), rng.uniform(0, 6, 4))))] * 30)
    t = rng.uniform(0, 2, rows.shape[0])
    block = dist.evaluate(rows, t)
    point = np.array([dist.dist_point(rows, i, t[i]) for i in range(rows.shape[0])])
    np.testing.assert_array_equal(block, point)


def _pair_block(rows, te, tm, hh, out, oute, outm, par, rot):
    n = rows.shape[0]
    for start in range(0, n, BLOCK):
        m = min(BLOCK, n - start)
        dist.dist_load(rows, np.arange(start, start + m), m, par)
        dist.dist_rot(par, m, hh, rot)
        dist.dist_eval_pair(par, rot, m, te[start:start + m], tm[start:start + m], oute, outm)
        for j in range(m):
            for w in range(4):
                out[start + j, 0, w] = oute[w * BLOCK + j]
                out[start + j, 1, w] = outm[w * BLOCK + j]


@pytest.mark.parametrize("h", [1e-3, 2.5e-3 / 3])
def test_disturbance_stage_pair_block_equals_point_and_rotates_exactly(h):
    """The RK4 step's end and midpoint τ_d: the block version (what the step uses) gives
    dist_pair_point's bits; the end is the direct evaluation's; the midpoint, rotated back from the
    end, is the disturbance at the midpoint time to rounding."""
    import numba

    rng = np.random.default_rng(2)
    rows = np.stack([dist.paper(), dist.none(),
                     dist.impulse([1, -2, 3, -4], start=0.5, base=dist.step_load(0.3, start=0.2, base=dist.sinusoidal(
                         rng.uniform(0, 1, 4), rng.uniform(0.5, 5, 4), rng.uniform(0, 6, 4))))] * 50)  # 2 blocks
    second = slice(1, 8, 2)  # the second sinusoid of each wheel, in use too
    rows[2::3, dist.AMPLITUDE:dist.AMPLITUDE + 8][:, second] = rng.uniform(0, 1, (50, 4))
    rows[2::3, dist.OMEGA:dist.OMEGA + 8][:, second] = rng.uniform(0.5, 5, (50, 4))
    hh = 0.5 * h
    te = rng.uniform(0, 30, rows.shape[0])
    te[:20] = rng.uniform(0.2, 0.6, 20)  # around the events' edges
    tm = te - hh
    block = np.zeros((rows.shape[0], 2, 4))
    numba.njit(_pair_block)(rows, te, tm, hh, block, np.empty(4 * BLOCK), np.empty(4 * BLOCK),
                            np.empty(dist.N_DIST * BLOCK), np.empty(dist.N_ROT * BLOCK))
    point = np.array([dist.dist_pair_point(rows, i, te[i], tm[i], hh) for i in range(rows.shape[0])])
    np.testing.assert_array_equal(block, point)
    np.testing.assert_array_equal(block[:, 0], dist.evaluate(rows, te))
    # to rounding: mostly that of the argument ω·t, which the direct evaluation has too (~1e-14 at t = 30 s)
    np.testing.assert_allclose(block[:, 1], dist.evaluate(rows, tm), rtol=0, atol=2e-13)
    early = te < 1.0
    np.testing.assert_allclose(block[early, 1], dist.evaluate(rows[early], tm[early]), rtol=0, atol=2e-15)


def test_sensor_noise_is_standard_normal_and_pairs_are_independent():
    """core.gaussian: N(0, 1) samples; the two halves of one Box-Muller draw are uncorrelated."""
    from scipy import stats

    from mecanum_env.core import gaussian

    x = np.array([[gaussian(np.uint64(777), k, c) for c in range(6)] for k in range(3000)])
    assert abs(x.mean()) < 0.03 and abs(x.std() - 1.0) < 0.03
    assert stats.kstest(x.ravel(), "norm").pvalue > 1e-3
    for p in range(3):
        assert abs(np.corrcoef(x[:, 2 * p], x[:, 2 * p + 1])[0, 1]) < 0.08
