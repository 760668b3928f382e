"""The paper reproduction: metric and claim logic (fast) and the reproduction itself (slow)."""

import json
import math

import numpy as np
import pytest

from baselines import metrics as M
from baselines.paper import CRITERIA, RunResult, evaluate_claims, main, reproduce, run_metrics, sweep_slopes
from baselines.rollout import Rollout


def _rollout(err: np.ndarray, tau: np.ndarray, dt: float = 0.1) -> Rollout:
    t = (np.arange(err.shape[0]) + 1) * dt
    n = err.shape[1]
    return Rollout(dt=dt, seeds=np.zeros(n, int), t=t, length=np.full(n, err.shape[0]),
                   diverged=np.zeros(n, bool), data={"error": err, "tau": tau})


def test_run_metrics_on_known_signals():
    steps = 100
    err = np.zeros((steps, 1, 3))
    err[:, 0, 0] = 0.01
    err[50:, 0, 1] = -0.002
    err[10, 0, 2] = 0.5
    tau = np.zeros((steps, 1, 4))
    tau[::2, 0, :] = 1.0  # a switching torque: |Δτ| = 1 every step
    m = run_metrics(_rollout(err, tau), late_from=5.05)
    np.testing.assert_allclose(m[0]["rmse"], [0.01, math.sqrt(0.5) * 0.002, 0.05], rtol=1e-12)
    np.testing.assert_allclose(m[0]["late_rmse"], [0.01, 0.002, 0.0], rtol=1e-12)
    np.testing.assert_allclose(m[0]["max_abs"], [0.01, 0.002, 0.5])
    # baselines.metrics.chattering_index: 4 wheels × 99 unit steps over 99 intervals of 0.1 s
    np.testing.assert_allclose(m[0]["chattering"], 4 * 99 / (99 * 0.1))  # N·m/s
    assert m[0]["chattering"] == pytest.approx(float(M.chattering_index(tau, dt=0.1)[0]))
    assert m[0]["diverged"] is False


def test_sweep_slopes_recover_a_power_law():
    w = [10.0, 20.0, 50.0, 100.0, 200.0]
    sweep = {"omega0": w,
             "a": [{"late_rmse": [3.0 / x, 4.0 / x, 0.0]} for x in w],
             "b": [{"late_rmse": [x**-1.6, 0.0, 0.0]} for x in w]}
    s = sweep_slopes(sweep)
    assert s["a"] == pytest.approx(-1.0) and s["b"] == pytest.approx(-1.6)


def _runs(**late: list[float]) -> dict[str, RunResult]:
    """Synthetic runs: every paper run tracks at 1 mm unless ``late`` says otherwise (keys with '_' for '/')."""
    keys = [f"{sc}/{ref}/{c}" for sc in ("s1", "s2") for ref in ("step", "circle") for c in ("ipd", "smc", "ipdsmc")]
    keys += ["s3/circle/ipd", "s3/circle/ipdsmc"]
    runs = {}
    for k in keys:
        lr = late.get(k.replace("/", "_"), [1e-3, 1e-3, 1e-3])
        runs[k] = RunResult(key=k, preset="", reference="", controller=k.split("/")[-1], gains={}, env={},
                            metrics={"late_rmse": lr, "rmse": lr, "max_abs": lr, "chattering": 0.0, "diverged": False})
    return runs


def test_claims_follow_the_criteria():
    tol = CRITERIA["track_tol_position"]
    # everything at 1 mm: 1 and 3 hold, 2 does not (the SMC tracks), 4 does not (nothing degrades)
    c = {x["claim"]: x["reproduced"] for x in evaluate_claims(_runs())}
    assert c == {1: True, 2: False, 3: True, 4: False}
    # the paper's picture: SMC off under the disturbance, iPD doubles at ω0 = 50, iPDSMC holds
    bad = [3 * tol] * 3
    runs = _runs(s2_step_smc=bad, s2_circle_smc=bad, s3_circle_ipd=[2e-3] * 3, s3_circle_ipdsmc=[1.1e-3] * 3)
    c = {x["claim"]: x["reproduced"] for x in evaluate_claims(runs)}
    assert c == {1: True, 2: True, 3: True, 4: True}
    # one axis of one ideal run off the tolerance breaks claim 1; a 2x gap at ω0 = 100 breaks claim 3
    runs = _runs(s1_circle_ipdsmc=[1e-3, 1.2 * tol, 1e-3], s2_step_ipd=[2e-3, 1e-3, 1e-3])
    c = {x["claim"]: x["reproduced"] for x in evaluate_claims(runs)}
    assert c[1] is False and c[3] is False
    # iPDSMC growing by 1.3x is not "holding"
    runs = _runs(s3_circle_ipd=[2e-3] * 3, s3_circle_ipdsmc=[1.3e-3] * 3)
    assert {x["claim"]: x["reproduced"] for x in evaluate_claims(runs)}[4] is False


def test_cli_help_and_argument_errors(capsys):
    with pytest.raises(SystemExit) as ex:
        main(["--help"])
    assert ex.value.code == 0
    out = capsys.readouterr().out
    assert "--duration" in out and "--out" in out and "--no-sweep" in out
    with pytest.raises(SystemExit) as ex:
        main(["--duration", "5", "--quiet"])
    assert ex.value.code == 2
    for bad in (["--omega0", "10,abc"], ["--omega0", "-5"], ["--duration", "nan"], ["--duration", "inf"],
                ["--duration", "x"]):
        with pytest.raises(SystemExit) as ex:
            main([*bad, "--quiet"])
        assert ex.value.code == 2
        assert bad[0] in capsys.readouterr().err.strip().splitlines()[-1]
    with pytest.raises(ValueError, match="omega0"):
        reproduce(duration=20.0, out_dir=None, omega0_values=[-1.0], log=None)


def test_cli_checks_the_output_folder_before_any_run(capsys, monkeypatch):
    from baselines.paper import cli

    monkeypatch.setattr(cli, "reproduce", lambda **k: pytest.fail("ran although --out is unwritable"))
    with pytest.raises(SystemExit) as ex:
        main(["--out", "/proc/x", "--quiet"])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("mecanum-paper: error:") and "--out" in err[-1]


def test_reproduce_writes_nothing_by_default():
    import inspect

    assert inspect.signature(reproduce).parameters["out_dir"].default is None  # exercised for real below


@pytest.mark.e2e
def test_cli_end_to_end_at_the_shortest_length(tmp_path, monkeypatch):
    """``mecanum-paper`` at 15 s episodes with a 2-point sweep: every file, with its provenance, and
    nothing anywhere else (it computes with ``reproduce(out_dir=None)``, then writes ``--out``)."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    out = tmp_path / "out"
    assert main(["--duration", "15", "--no-sensitivity", "--omega0", "50,100", "--out", str(out), "--quiet"]) == 0
    assert list(cwd.iterdir()) == []
    tmp_path = out
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["provenance"]["command"].startswith("mecanum-paper --duration 15")
    assert {"git_revision", "git_dirty", "versions"} <= set(doc["provenance"])
    # at 15 s the late window starts when the step turns, so only the circle's checks are length-independent
    checks = doc["claims"][0]["checks"]
    assert checks["circle/ipd"] and checks["circle/smc"] and checks["circle/ipdsmc"]
    runs = doc["runs"]
    assert runs["s2/circle/smc"]["chattering"] > 100 * runs["s2/circle/ipdsmc"]["chattering"]
    assert doc["sweep"]["omega0"] == [50.0, 100.0]
    md = (tmp_path / "claims.md").read_text()
    assert "Generated by `mecanum-paper --duration 15" in md and "chattering_index" in md
    for name in ("fig3_ideal_step", "fig4_ideal_circle", "fig5_disturbed_step", "fig6_disturbed_circle",
                 "fig7_omega50_circle", "fig8_omega50_errors", "fig_omega0_sweep"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    assert not (tmp_path / "fig_sensitivity.png").exists()
    files = json.loads((tmp_path / "paper.provenance.json").read_text())["files"]
    assert set(files) >= {"metrics.json", "claims.md", "fig3_ideal_step.png"}


@pytest.mark.slow
@pytest.mark.e2e
def test_reproduction_at_reduced_length(tmp_path):
    """21 s episodes (late window t >= 14 s) and a 4-point ω0 sweep; bounds from the measured numbers.

    Measured at this length (mm, mrad): ideal late RMSE <= 0.37 (iPD), 0.13 (SMC), 0.04 (iPDSMC);
    disturbed SMC 0.08-0.13, iPD/iPDSMC at ω0 = 100 ratio 3.1-3.4; growth 100 → 50: iPD 2.03-2.06,
    iPDSMC 3.07; sweep slopes iPD −1.00, iPDSMC −1.58 (disturbed) / −1.67 (ideal).
    """
    res = reproduce(duration=21.0, out_dir=tmp_path, sweep=True, sensitivity=False,
                    omega0_values=(20.0, 50.0, 100.0, 200.0), log=None)
    claims = {c["claim"]: c for c in res.claims}
    lr = {k: np.asarray(r.metrics["late_rmse"]) for k, r in res.runs.items()}
    # claim 1 holds, with a margin of 10x on the tolerance
    assert claims[1]["reproduced"]
    for ref in ("step", "circle"):
        for ctl in ("ipd", "smc", "ipdsmc"):
            assert np.all(lr[f"s1/{ref}/{ctl}"] < 0.1 * CRITERIA["track_tol_position"])
    # claim 2 does not: the SMC's k = 0.8 exceeds the disturbance's 0.43 m/s², and it tracks best
    assert not claims[2]["reproduced"]
    assert res.disturbance_bound[0] == pytest.approx(0.4285, rel=1e-3)
    for ref in ("step", "circle"):
        assert np.all(lr[f"s2/{ref}/smc"] < 3e-4)
        assert np.all(lr[f"s2/{ref}/smc"][:2] < 0.5 * lr[f"s2/{ref}/ipdsmc"][:2])
        assert res.runs[f"s2/{ref}/smc"].metrics["chattering"] > 1000 * res.runs[f"s2/{ref}/ipdsmc"].metrics["chattering"]
    # claim 3 does not: at ω0 = 100 the iPDSMC's late error is already about 3x smaller
    assert not claims[3]["reproduced"]
    for ref in ("step", "circle"):
        ratio = lr[f"s2/{ref}/ipd"][:2] / lr[f"s2/{ref}/ipdsmc"][:2]
        assert np.all((ratio > 2.5) & (ratio < 4.0)), ratio
    # claim 4 does not: both degrade, the iPDSMC by more (≈ 2^{1/β} = 3.2 against 2), though it stays better
    assert not claims[4]["reproduced"]
    g_ipd = lr["s3/circle/ipd"][:2] / lr["s2/circle/ipd"][:2]
    g_smc = lr["s3/circle/ipdsmc"][:2] / lr["s2/circle/ipdsmc"][:2]
    assert np.all((g_ipd > 1.8) & (g_ipd < 2.3)), g_ipd
    assert np.all((g_smc > 2.7) & (g_smc < 3.6)), g_smc
    assert np.all(lr["s3/circle/ipdsmc"][:2] < lr["s3/circle/ipd"][:2])
    # the sweep: error ∝ ω0^-1 for iPD, ∝ ω0^-1/β for iPDSMC
    slopes = res.sweep["slopes"]
    for preset in ("ideal", "disturbed"):
        assert -1.1 < slopes[f"{preset}/ipd"] < -0.9
        assert -1.8 < slopes[f"{preset}/ipdsmc"] < -1.45
    # what it wrote
    for name in ("fig3_ideal_step", "fig4_ideal_circle", "fig5_disturbed_step", "fig6_disturbed_circle",
                 "fig7_omega50_circle", "fig8_omega50_errors", "fig_omega0_sweep"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert [c["reproduced"] for c in doc["claims"]] == [True, False, False, False]
    assert "not reproduced" in (tmp_path / "claims.md").read_text()
