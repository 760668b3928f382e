"""The benchmark: paired episodes, rows per policy × scenario × seed, the report and the CLI."""

import csv
import json
import math

import numpy as np
import pytest

from baselines import make_policy
from baselines import metrics as M
from baselines.benchmark import default_policies, main, make_table, run_benchmark
from baselines.rollout import rollout
from baselines.suites import SEED_BASE, SUITES, suite_specs


def _entries(labels):
    return [e for e in default_policies(tuned_file=None) if e.label in labels]


def test_every_policy_sees_the_same_episode():
    opts = [dict(SUITES["randomized"][0].options)] * 3
    a = rollout(make_policy("ipdsmc"), seeds=[5, 6, 7], env_options=opts, duration=0.2)
    b = rollout(make_policy("ipd"), seeds=[5, 6, 7], env_options=opts, duration=0.2)
    np.testing.assert_array_equal(a.params, b.params)
    np.testing.assert_array_equal(a.initial_state, b.initial_state)
    assert a.reference_names == b.reference_names
    assert not np.array_equal(a["state"], b["state"])  # different controllers, different trajectories


def test_seeds_are_disjoint_between_uses():
    bench = {s for spec in suite_specs() for s in spec.seeds("benchmark", 32)}
    assert max(bench) < SEED_BASE["tune"]
    assert not bench & set(suite_specs(["randomized"])[0].seeds("tune", 16))


def test_run_benchmark_writes_rows_table_and_plots(tmp_path):
    labels = ["iPD (paper)", "iPDSMC (paper)"]
    rows, text = run_benchmark(_entries(labels), suites=["paper", "noisy"], n_seeds=2, duration=1.0, out=tmp_path,
                               plots=True, show_progress=False)
    n_paper = len(SUITES["paper"])
    assert len(rows) == 2 * (n_paper + 2)
    with open(tmp_path / "benchmark.csv") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert len(csv_rows) == len(rows)
    assert set(M.EPISODE_KEYS) <= set(csv_rows[0])
    assert "## Suite `paper`" in text and "## Suite `noisy`" in text and "Paired against iPDSMC (paper)" in text
    assert (tmp_path / "benchmark.md").read_text().strip() == text.strip()
    assert (tmp_path / "plots" / "rmse_by_suite.png").stat().st_size > 1000
    assert (tmp_path / "plots" / "paper_ideal-circle.png").stat().st_size > 1000
    # a row's metrics are the metrics of its episode
    r = next(r for r in rows if r["policy"] == "iPD (paper)" and r["scenario"] == "ideal-circle")
    data = rollout(make_policy("ipd"), seeds=[r["seed"]], options={"preset": "ideal", "reference": "circle"},
                   duration=1.0)
    m = M.episode_metrics(data["error"], data["tau"], dt=data.dt, limit=20.0, late_window=5.0, length=data.length)
    assert r["rmse_pos"] == pytest.approx(float(m["rmse_pos"][0]), rel=1e-5)


def test_omega0_override_becomes_a_per_robot_gain():
    from baselines.benchmark import evaluate_policy_on
    from baselines.suites import ScenarioSpec

    specs = [ScenarioSpec("t", "w100", {"reference": "circle"}, n_seeds=1),
             ScenarioSpec("t", "w50", {"reference": "circle"}, n_seeds=1, policy_overrides={"omega0": 50.0})]
    entry = _entries(["iPDSMC (paper)"])[0]
    pol = entry.make(1e-3, {"omega0": np.array([[100.0] * 3, [50.0] * 3])})
    np.testing.assert_array_equal(pol.controller.gains["omega0"][:, 0], [100.0, 50.0])
    rows, _ = evaluate_policy_on(entry, specs, n_seeds=1, duration=2.0)
    alone = rollout(make_policy("ipdsmc", omega0=50.0), seeds=[0], options={"reference": "circle"}, duration=2.0)
    m = M.episode_metrics(alone["error"], alone["tau"], dt=alone.dt, limit=20.0, late_window=5.0, length=alone.length)
    assert rows[1]["rmse_pos"] == pytest.approx(float(m["rmse_pos"][0]), rel=1e-6)
    assert rows[0]["rmse_pos"] != pytest.approx(rows[1]["rmse_pos"], rel=1e-3)


def test_table_paired_differences_and_win_rates():
    rows = []
    for seed in range(4):
        for pol, v in (("A", 1.0 + seed), ("iPDSMC (paper)", 2.0 + seed)):
            row = {k: 0.0 for k in M.EPISODE_KEYS}
            row.update(policy=pol, suite="s", scenario="x", seed=seed, rmse_pos=v, failed=False)
            rows.append(row)
    text = make_table(rows, policies=["A", "iPDSMC (paper)"], suites=["s"])
    # 1 m less position RMSE is 1e3 mm and 100 cost units of J
    assert "| A | -1e+03 [-1e+03, -1e+03] | -100 [-100, -100] | 100% | 4 |" in text


def test_tables_show_j_and_every_rows_budget():
    """Each suite table has J (the tuner's cost, default weights) beside the RMSE; the budget table names
    what each row cost, and a fixed-gain row costs nothing."""
    rows = []
    for seed in range(3):
        row = {k: 0.0 for k in M.EPISODE_KEYS}
        row.update(policy="A", suite="s", scenario="x", seed=seed, rmse_pos=0.002, rmse_phi=math.radians(0.5),
                   chattering=300.0, failed=False)
        rows.append(row)
    budgets = {"A": {"method": "mecanum-tune", "evaluations": "10 trials", "robot_s": 4800.0, "wall_s": 12.0}}
    text = make_table(rows, policies=["A"], suites=["s"], budgets=budgets)
    assert "| A | 2 [2, 2] | 1 [1, 1] |" in text  # J = 0.2 + 0.5 + 0.3
    assert "| A | mecanum-tune | 10 trials | 4,800 | 12 |" in text
    text = make_table(rows, policies=["A"], suites=["s"], budgets={})
    assert "| A | fixed gains (nothing tuned or learned) | – | 0 | 0 |" in text
    assert "cost to obtain" not in make_table(rows, policies=["A"], suites=["s"])


def test_default_rows_state_their_budgets():
    from baselines.benchmark.policies import TUNED_LABELS

    entries = {e.label: e for e in default_policies()}
    for label in TUNED_LABELS.values():
        if label in entries:
            b = entries[label].info["budget"]
            assert b["robot_s"] > 0 and "trials" in b["evaluations"]
    assert "budget" not in entries["iPDSMC (paper)"].info


def test_cli_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--seeds", "0"])
    assert e.value.code == 2
    with pytest.raises(SystemExit):
        main(["--suites", "nope"])
    with pytest.raises(SystemExit):
        main(["--policies", "nope", "--no-progress"])
    assert "--policies: unknown" in capsys.readouterr().err


def test_computed_torque_knows_each_episodes_true_plant():
    from mecanum_env import RobotParams

    entry = _entries(["computed torque (true model)"])[0]
    pol = entry.make(1e-3, {})
    opts = [dict(SUITES["randomized"][0].options)] * 2
    data = rollout(pol, seeds=[1, 2], env_options=opts, duration=0.1)
    inv = pol.controller.inverse
    assert inv.rows == 2
    truth = [RobotParams.from_array(row) for row in data.params]
    assert truth[0] != truth[1] and truth[0] != RobotParams()
    assert {m for m in inv.models} == set(truth)


def test_lumped_truth_matches_the_observer_in_steady_state():
    from baselines.benchmark import lumped_truth

    pol = make_policy("ipdsmc")
    data = rollout(pol, seeds=[0], options={"preset": "ideal", "reference": "circle"}, duration=3.0,
                   record_components=("F_hat",))
    F = lumped_truth(pol, data)
    err = np.abs(data.components["F_hat"][1000:, 0] - F[1000:, 0])
    assert F.shape == data["qdd"].shape
    assert np.median(err) < 0.05 * np.median(np.abs(F[1000:, :2])) + 1e-3


def test_sweeps_write_rows_and_plots(tmp_path):
    from baselines.benchmark import run_sweeps, sweep_factors

    rows = run_sweeps(_entries(["iPDSMC (paper)"]), n_seeds=2, duration=0.5, out=tmp_path, factors=["omega0"])
    values = sweep_factors()["omega0"][1]
    assert len(rows) == 2 * len(values)
    assert sorted({r["value"] for r in rows}) == sorted(values)
    assert (tmp_path / "sweeps.csv").is_file() and (tmp_path / "plots" / "sweep_omega0.png").stat().st_size > 1000
    prov = json.loads((tmp_path / "sweeps.provenance.json").read_text())
    assert set(prov["files"]) == {"sweeps.csv", "plots/sweep_omega0.png"} and prov["n_seeds"] == 2


def test_an_interrupted_benchmark_resumes(tmp_path, monkeypatch):
    import baselines.benchmark.run as R

    entries = _entries(["iPD (paper)", "iPDSMC (paper)"])
    kw = dict(suites=["paper"], n_seeds=1, duration=0.3, plots=False, show_progress=False)
    R.run_benchmark(entries, out=tmp_path / "whole", **kw)
    calls = []
    real = R.evaluate_policy_on

    def flaky(entry, *a, **k):
        calls.append(entry.label)
        if entry.label == "iPDSMC (paper)" and calls.count(entry.label) == 1:
            raise KeyboardInterrupt
        return real(entry, *a, **k)

    monkeypatch.setattr(R, "evaluate_policy_on", flaky)
    out = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        R.run_benchmark(entries, out=out, **kw)
    assert not (out / "benchmark.csv").exists()
    assert sorted(p.suffix for p in (out / ".partial").iterdir()) == [".json", ".npz"]  # no pickle
    rows, _ = R.run_benchmark(entries, out=out, **kw)
    assert calls == ["iPD (paper)", "iPDSMC (paper)", "iPDSMC (paper)"]  # iPD was not run again
    assert len(rows) == 2 * len(SUITES["paper"]) and not (out / ".partial").exists()
    assert (out / "benchmark.csv").read_bytes() == (tmp_path / "whole" / "benchmark.csv").read_bytes()


def test_recordings_are_nan_exactly_past_an_episodes_end():
    class PushOne:
        """iPDSMC on every robot but robot 1, which gets full torque on every wheel and diverges."""

        def __init__(self):
            self.inner = make_policy("ipdsmc")
            self.controller = self.inner.controller

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            act, state = self.inner.predict(obs, state=state, episode_start=episode_start)
            act = np.array(act)
            act[1] = 20.0
            return act, state

    data = rollout(PushOne(), seeds=[0, 1, 2], options={"preset": "ideal", "reference": "circle"}, duration=3.0,
                   record=("state", "error", "tau", "reward"), record_components=("F_hat",))
    n = int(data.length[1])
    assert data.diverged.tolist() == [False, True, False] and 0 < n < data.t.size == int(data.length[0])
    for arr in (*data.data.values(), data.components["F_hat"]):
        assert np.isfinite(arr[:, [0, 2]]).all() and np.isfinite(arr[:n, 1]).all() and np.isnan(arr[n:, 1]).all()


@pytest.mark.parametrize("torch_loaded", [True, False])
def test_two_jobs_give_the_rows_of_one_job_with_models_where_torch_allows(tmp_path, monkeypatch, torch_loaded):
    """With torch imported, models run in this process and controllers in a worker; without, the
    workers take the models too. Either way the rows are those of one job."""
    import os

    import baselines.benchmark.run as run_mod
    from baselines.registry import PolicyEntry

    pids = tmp_path / "made_in.txt"

    def make_model(dt, overrides):  # stands for a trained model
        with open(pids, "a") as f:
            f.write(f"{os.getpid()}\n")
        return make_policy("ipdsmc", dt=dt, **overrides)

    monkeypatch.setattr(run_mod, "models_may_fork", lambda: not torch_loaded)
    model = tmp_path / "m.zip"
    model.write_bytes(b"weights")
    entries = [*_entries(["iPD (paper)", "SMC (paper)", "iPDSMC (paper)"]),
               PolicyEntry("model", make_model, {"model": str(model)})]
    kw = {"suites": ["randomized", "saturated"], "n_seeds": 1, "duration": 0.2, "show_progress": False}
    run_benchmark(entries, out=tmp_path / "two", jobs=2, plots=True, **kw)
    made_in = [int(x) for x in pids.read_text().split()]
    assert len(made_in) == 1 and (made_in[0] == os.getpid()) == torch_loaded
    run_benchmark(entries, out=tmp_path / "one", jobs=1, plots=False, **kw)
    assert (tmp_path / "two" / "benchmark.csv").read_bytes() == (tmp_path / "one" / "benchmark.csv").read_bytes()
    prov = json.loads((tmp_path / "two" / "benchmark.provenance.json").read_text())
    plots = sorted(p.relative_to(tmp_path / "two").as_posix() for p in (tmp_path / "two" / "plots").iterdir())
    assert plots == sorted(f for f in prov["files"] if f.startswith("plots/")) and len(plots) == 3
