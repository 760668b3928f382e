"""Tuning: search spaces, the cost, studies on SQLite/PostgreSQL, workers, holdout, file, CLI.

Bad inputs: tests/test_tuning_errors.py; faults (signals, killed workers): tests/test_tuning_faults.py;
default paths: tests/test_tuning_paths.py.

Everything runs tiny studies (a few trials of 1-2 episodes of 0.5-1 s). The PostgreSQL test needs
``MECANUM_PG_URL`` (``.ci/run`` starts a server and sets it).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import uuid
from pathlib import Path

import numpy as np
import optuna
import pytest

from tuning import spaces
from tuning.cli import build_parser, configs_from_args, main
from tuning.config import TuneConfig, TuneError, signature
from tuning.export import export_pareto
from tuning.gainsfile import write_tuned_gains
from tuning.objective import CostSpec, EvalSpec, episode_costs, evaluate, robust_mean
from tuning.selection import select_winner
from tuning.storage import STORAGE_ENV, open_storage
from tuning.study import open_study, study_counts
from tuning.worker import run_worker
from tuning.workers import worker_command, worker_environment

optuna.logging.set_verbosity(optuna.logging.WARNING)

TINY = ["--episodes", "2", "--duration", "0.5", "--report-every", "0.25", "--holdout-episodes", "2", "--top", "2",
        "--no-progress"]


def _tiny_cfg(tmp_path: Path, **kw) -> TuneConfig:
    base = {"controller": "ipdsmc", "trials": 4, "batch": 2, "seed": 0, "storage": str(tmp_path / "s.db"),
                "eval": EvalSpec(episodes=2, duration=0.5, report_every=0.25), "holdout_episodes": 2, "top": 2,
                "output": tmp_path / "tuned.json", "plots_dir": None, "progress": False}
    base.update(kw)
    return TuneConfig(**base)


def _url(tmp_path: Path) -> str:
    return "sqlite:///" + str(tmp_path / "s.db")


# ------------------------------------------------------------------------------------------ spaces

def test_paper_gains_agree_with_baselines():
    from baselines import PAPER_GAINS

    for ctrl in spaces.CONTROLLERS:
        assert spaces.PAPER_GAINS[ctrl] == PAPER_GAINS[ctrl]


@pytest.mark.parametrize("ctrl", spaces.CONTROLLERS)
def test_space_builds_in_constraints_and_every_draw_is_a_valid_policy(ctrl):
    from baselines import make_policy

    space = spaces.search_space(ctrl, tune_alpha=True)
    for name, d in space.items():
        assert d.low > 0, name  # positive gains
        if d.high / d.low >= 100:
            assert d.log, f"{name} spans decades but is not log-scaled"
    if ctrl == "ipdsmc":
        assert space["gamma"].low > 1 and 0 < space["beta"].low and space["beta"].high < 1
        assert {"lam", "k1", "k2", "gamma", "beta", "omega0", "alpha"} == set(space)
        assert "alpha" not in spaces.search_space(ctrl)  # optional
    # the starting point is inside: the paper's gains (except the SMC's Φ = 0, clipped to the log range's
    # floor), and for the boost the residual's earlier constant on the shipped tuned base
    paper = spaces.paper_params(ctrl, tune_alpha=True)
    for name, v in paper.items():
        if not (ctrl == "smc" and name == "boundary_layer"):
            assert v == spaces.reference_gains(ctrl)[name]
    if ctrl == "ipdsmc_boost":
        assert set(space) == {"boost_x", "boost_y", "boost_yaw", "boost_gate"}
        assert spaces.reference_gains(ctrl) == {**spaces.boost_base_gains(), **spaces.BOOST_START}
        assert "base" in spaces.space_signature(ctrl)  # another base is another study
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(30):
        trial = study.ask()
        gains = spaces.suggest(ctrl, trial, tune_alpha=True)
        assert set(gains) == set(spaces.PAPER_GAINS[ctrl])
        make_policy(ctrl, **gains)  # raises on any out-of-range gain
        if ctrl == "ipdsmc":
            assert gains["gamma"] > 1 and 0 < gains["beta"] < 1
            assert trial.user_attrs["leso_beta2"] == pytest.approx(gains["omega0"] ** 2)  # derived attrs
        study.tell(trial, 0.0)


def test_signature_mismatch_names_the_difference():
    a = {"controller": "ipd", "space": {"kp": 1}}
    spaces.check_signature(a, dict(a), study_name="s")
    with pytest.raises(spaces.SignatureMismatch, match="controller"):
        spaces.check_signature(a, {"controller": "ipdsmc", "space": {"kp": 1}}, study_name="s")
    with pytest.raises(spaces.SignatureMismatch, match="not created by mecanum-tune"):
        spaces.check_signature(None, a, study_name="s")


# ------------------------------------------------------------------------------------------- cost

def test_robust_mean_and_penalty_analytic():
    cost = CostSpec()
    assert robust_mean(np.array([1.0, 2.0, 3.0, 4.0]), cost) == pytest.approx(0.5 * 2.5 + 0.5 * 4.0)
    J, tr, ch = episode_costs(np.array([0.01, 0.5]), np.array([math.radians(1), 0.1]), np.array([1000.0, 50.0]),
                              np.array([False, True]), np.array([np.nan, 7.5]), 30.0, cost)
    assert J[0] == pytest.approx(3.0) and tr[0] == pytest.approx(2.0) and ch[0] == pytest.approx(1.0)
    assert J[1] == tr[1] == ch[1] == pytest.approx(1000.0 * (2 - 0.25))
    # a failed episode costs more than any surviving one can (errors within the divergence bounds)
    worst_alive = 1.0 / cost.position_scale + 1.5 / cost.heading_scale + 4 * 40 / 1e-3 / cost.chatter_scale
    assert cost.fail_penalty > worst_alive


def test_cost_matches_rollout_metrics_and_batching_is_exact():
    from baselines import PAPER_GAINS, make_policy
    from baselines import metrics as M
    from baselines.rollout import rollout

    spec = EvalSpec(episodes=2, duration=1.0)
    g1 = dict(PAPER_GAINS["ipdsmc"])
    g2 = dict(g1, omega0=40.0, k2=5.0)
    both = evaluate("ipdsmc", [g1, g2], spec=spec)
    for g, res in zip([g1, g2], both):
        ro = rollout(make_policy("ipdsmc", **g), seeds=spec.seeds, options=dict(spec.options), duration=1.0,
                     record=("error", "tau"), record_components=False)
        m = M.episode_metrics(ro["error"], ro["tau"], dt=ro.dt, limit=5.0, late_window=0.5, length=ro.length,
                              diverged=ro.diverged)
        np.testing.assert_allclose(res.rmse_pos, m["rmse_pos"], rtol=1e-6)  # rollout stores float32
        np.testing.assert_allclose(res.rmse_phi, m["rmse_phi"], rtol=1e-6)
        np.testing.assert_allclose(res.chattering_index, m["chattering"], rtol=1e-6)
        J, _, _ = episode_costs(m["rmse_pos"], m["rmse_phi"], m["chattering"], m["failed"], np.full(2, np.nan), 1.0,
                                CostSpec())
        assert res.cost == pytest.approx(float(robust_mean(J, CostSpec())), rel=1e-6)
    assert both[0].cost != both[1].cost
    alone = evaluate("ipdsmc", [g2], spec=spec)[0]
    assert alone.cost == pytest.approx(both[1].cost, rel=1e-12)  # a trial's cost does not depend on its batch


def test_divergence_gets_the_documented_penalty():
    from baselines import PAPER_GAINS

    # the robot starts 0.95 m behind a circle that moves away: weak gains diverge, the paper's recover
    spec = EvalSpec(episodes=2, duration=1.0, options={"preset": "ideal", "reference": "circle",
                                                            "initial_state": [-0.95, 0.6, 0.0]})
    weak, paper = evaluate("ipd", [dict(PAPER_GAINS["ipd"], kp=0.1, kd=0.1, omega0=5.0), PAPER_GAINS["ipd"]],
                           spec=spec)
    assert weak.failed.all() and not paper.failed.any()
    np.testing.assert_allclose(weak.episode_cost, 1000.0 * (2 - weak.fail_time / 1.0))
    assert weak.cost > 1000 > paper.cost


def test_non_finite_control_fails_the_episode(monkeypatch):
    import baselines

    real = baselines.make_policy

    class NaNAfter:
        def __init__(self, inner):
            self.inner, self.k = inner, 0

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            act, _ = self.inner.predict(obs, episode_start=episode_start)
            self.k += 1
            if self.k > 100:
                act = act.copy()
                act[:2] = np.nan  # robots 0-1 = trial 0's two episodes
            return act, None

    monkeypatch.setattr(baselines, "make_policy", lambda *a, **k: NaNAfter(real(*a, **k)))
    from baselines import PAPER_GAINS

    bad, good = evaluate("ipd", [PAPER_GAINS["ipd"], PAPER_GAINS["ipd"]], spec=EvalSpec(episodes=2, duration=0.5))
    assert bad.failed.all() and np.allclose(bad.fail_time, 0.1)
    assert not good.failed.any() and good.cost < 1000


def test_checkpoints_report_running_costs_and_stop_trials():
    from baselines import PAPER_GAINS

    seen = []

    def cb(t, costs):
        seen.append((t, list(costs)))
        return [1] if t == pytest.approx(0.25) else []

    spec = EvalSpec(episodes=2, duration=1.0, report_every=0.25)
    g = [PAPER_GAINS["ipd"], dict(PAPER_GAINS["ipd"], kp=30.0)]
    res = evaluate("ipd", g, spec=spec, on_checkpoint=cb)
    assert [t for t, _ in seen] == pytest.approx([0.25, 0.5, 0.75])  # not at the end
    assert seen[1][1][1] is None  # the stopped trial is no longer reported
    assert res[1].pruned_at == pytest.approx(0.25) and res[1].cost == pytest.approx(seen[0][1][1])
    assert res[0].pruned_at is None
    assert res[0].cost == pytest.approx(evaluate("ipd", g[:1], spec=spec)[0].cost, rel=1e-12)


# ---------------------------------------------------------------------------------------- studies

def test_tiny_study_is_reproducible_with_a_fixed_seed(tmp_path):
    def run(sub, seed):
        cfg = _tiny_cfg(tmp_path / sub, seed=seed)
        (tmp_path / sub).mkdir()
        run_worker(cfg)
        st = optuna.load_study(study_name=cfg.name, storage=_url(tmp_path / sub))
        return [(t.number, t.params, t.value, t.state.name) for t in st.trials]

    a, b, c = run("a", 0), run("b", 0), run("c", 1)
    assert a == b
    assert len(a) == 4 and a[0][1] == spaces.paper_params("ipdsmc")  # trial 0: the paper's gains
    assert [t[1] for t in a[1:]] != [t[1] for t in c[1:]]  # the seed matters


def test_resume_continues_to_the_total_and_keeps_trials(tmp_path):
    cfg = _tiny_cfg(tmp_path, trials=2)
    assert run_worker(cfg) == 2
    assert run_worker(_tiny_cfg(tmp_path, trials=5)) == 3
    st = optuna.load_study(study_name=cfg.name, storage=_url(tmp_path))
    assert [t.number for t in st.trials] == [0, 1, 2, 3, 4]
    assert run_worker(_tiny_cfg(tmp_path, trials=5)) == 0


def test_ctrl_c_saves_finished_trials_and_a_rerun_resumes(tmp_path, monkeypatch):
    import tuning.worker as ts

    real = ts.evaluate
    calls = {"n": 0}

    def interrupt_second(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(ts, "evaluate", interrupt_second)
    argv = ["--controller", "ipd", "--trials", "4", "--batch", "2", "--storage", str(tmp_path / "s.db"),
            "--no-holdout", "--no-plots", *TINY]
    assert main(argv) == 130
    st = optuna.load_study(study_name="ipd", storage=_url(tmp_path))
    assert [t.state.name for t in st.trials] == ["COMPLETE", "COMPLETE", "FAIL", "FAIL"]
    monkeypatch.setattr(ts, "evaluate", real)
    assert main(argv) == 0
    c = study_counts(optuna.load_study(study_name="ipd", storage=_url(tmp_path)))
    assert c["COMPLETE"] + c["PRUNED"] == 4 and c["FAIL"] == 2 and c["RUNNING"] == 0


def test_median_pruner_prunes_trials_worse_than_the_median(tmp_path):
    cfg = _tiny_cfg(tmp_path, controller="ipd", trials=7, batch=2, eval=EvalSpec(episodes=1, duration=1.0,
                                                                                  report_every=0.25))
    study = open_study(cfg)  # trial 0 (paper gains) waits in the queue
    dists = spaces.search_space("ipd")
    for _ in range(5):  # five finished trials that were excellent at every checkpoint
        study.add_trial(optuna.trial.create_trial(params=spaces.paper_params("ipd"), distributions=dists, value=1e-6,
                                                  intermediate_values={250: 1e-6, 500: 1e-6, 750: 1e-6}))
    study.enqueue_trial({"kp": 0.1, "kd": 0.1, "omega0": 5.0})
    run_worker(cfg)
    st = optuna.load_study(study_name=cfg.name, storage=_url(tmp_path))
    new = [st.trials[0], st.trials[6]]  # the paper's gains (queued first) and the bad gains
    assert new[1].params == {"kp": 0.1, "kd": 0.1, "omega0": 5.0}
    assert [t.state.name for t in new] == ["PRUNED", "PRUNED"]
    assert all(t.user_attrs["pruned_at_s"] == pytest.approx(0.25) and list(t.intermediate_values) == [250]
               for t in new)


def test_a_checkpoint_prunes_exactly_the_trials_that_should_prune_says(tmp_path):
    """The batch's checkpoint reads the study once for all its trials: the same decisions as Optuna's own
    per-trial ``Trial.should_prune``, on a study with a spread of finished trials."""
    from tuning.worker import _pruning_callback

    cfg = _tiny_cfg(tmp_path, controller="ipd")
    study = open_study(cfg)
    dists = spaces.search_space("ipd")
    for v in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        study.add_trial(optuna.trial.create_trial(params=spaces.paper_params("ipd"), distributions=dists, value=v,
                                                  intermediate_values={250: v, 500: v}))
    trials = [study.ask() for _ in range(6)]
    costs = [0.5, 3.4, 3.6, 9.0, None, 3.5]  # None: a trial the batch stopped earlier
    stop = _pruning_callback(trials, cfg)(0.25, costs)
    expected = [j for j, (t, c) in enumerate(zip(trials, costs)) if c is not None and t.should_prune()]
    assert stop == expected == [2, 3]


def test_sqlite_storage_pops_a_queued_trial_once(tmp_path):
    """Optuna's WAITING → RUNNING step relies on SELECT ... FOR UPDATE, which SQLite ignores: without
    open_storage's BEGIN IMMEDIATE, concurrent workers run the same queued trial (seen: 14 in 10 rounds)."""
    import threading
    from collections import Counter

    url = _url(tmp_path)
    main_study = optuna.create_study(storage=open_storage(url), study_name="r")
    n = 6
    studies = [optuna.load_study(study_name="r", storage=open_storage(url)) for _ in range(n)]
    for _ in range(5):
        main_study.enqueue_trial({"x": 0.5})
        barrier, got = threading.Barrier(n), [None] * n

        def ask(i, barrier=barrier, got=got):
            barrier.wait()
            trial = studies[i].ask()
            trial.suggest_float("x", 0.0, 1.0)
            got[i] = trial.number

        threads = [threading.Thread(target=ask, args=(i,)) for i in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert max(Counter(got).values()) == 1, got
        for t in main_study.get_trials(states=(optuna.trial.TrialState.RUNNING,)):
            main_study.tell(t.number, 0.0)
    assert sum(1 for t in main_study.trials if t.params == {"x": 0.5}) == 5


def test_two_workers_on_one_sqlite_file_share_the_study(tmp_path):
    argv = ["--controller", "ipd", "--trials", "6", "--batch", "1", "--workers", "2", "--storage",
            str(tmp_path / "s.db"), "--no-holdout", "--no-plots", *TINY]
    assert main(argv) == 0
    _check_shared(optuna.load_study(study_name="ipd", storage=_url(tmp_path)), 6)


def _check_shared(st: optuna.Study, n: int) -> None:
    """Exactly ``n`` finished trials, none running, none duplicated; both workers worked."""
    trials = st.trials
    finished = [t for t in trials if t.state.name in ("COMPLETE", "PRUNED")]
    assert len(finished) == n and not [t for t in trials if t.state.name == "RUNNING"]
    assert [t.number for t in trials] == list(range(len(trials)))
    assert all(t.user_attrs.get("over_budget") for t in trials if t.state.name == "FAIL")
    assert len({tuple(sorted(t.params.items())) for t in finished}) == n  # none duplicated
    assert {t.user_attrs["worker"] for t in finished} == {0, 1}  # both worked


@pytest.mark.postgres
def test_two_workers_on_postgresql(tmp_path):
    url = os.environ.get("MECANUM_PG_URL")
    if not url:
        pytest.skip("MECANUM_PG_URL is not set (.ci/run starts a PostgreSQL server and sets it)")
    name = f"ci-{uuid.uuid4().hex[:8]}"
    argv = ["--controller", "ipd", "--trials", "6", "--batch", "1", "--workers", "2", "--storage", url,
            "--study-name", name, "--no-holdout", "--no-plots", *TINY]
    try:
        assert main(argv) == 0
        _check_shared(optuna.load_study(study_name=name, storage=open_storage(url)), 6)
    finally:
        with contextlib.suppress(KeyError):
            optuna.delete_study(study_name=name, storage=open_storage(url))


# --------------------------------------------------------------------------------------- errors

@pytest.mark.parametrize("url, shown", [("nosuchdb://host/x", "nosuchdb://host/x"),
                                        ("not-a-url", "not-a-url"),
                                        ("postgresql://me:s3cret@127.0.0.1:1/db", "127.0.0.1:1"),
                                        ("sqlite://", "sqlite://")])
def test_bad_storage_url_is_a_clear_error(url, shown, capsys, tmp_path):
    assert main(["--storage", url, "--trials", "1", *TINY]) == 2
    err = capsys.readouterr().err
    assert shown in err and "sqlite:///" in err and "postgresql://" in err
    assert "s3cret" not in err


def test_study_with_another_space_or_objective_is_refused(tmp_path, capsys):
    cfg = _tiny_cfg(tmp_path, controller="ipd", study_name="mine")
    open_study(cfg)
    open_study(cfg)  # same signature: resumes
    with pytest.raises(TuneError, match="different search space"):
        open_study(_tiny_cfg(tmp_path, controller="ipdsmc", study_name="mine"))
    with pytest.raises(TuneError, match="evaluation"):
        open_study(_tiny_cfg(tmp_path, controller="ipd", study_name="mine", eval=EvalSpec(episodes=3, duration=0.5,
                                                                                           report_every=0.25)))
    assert main(["--controller", "smc", "--study-name", "mine", "--storage", str(tmp_path / "s.db"), *TINY]) == 2
    assert "different search space" in capsys.readouterr().err


def test_unknown_flags_are_argparse_errors():
    with pytest.raises(SystemExit) as exc:
        main(["--bogus"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit):
        main(["--trials", "0"])


def test_worker_command_round_trips_and_carries_no_storage_url(tmp_path, monkeypatch):
    cfg = _tiny_cfg(tmp_path, multi_objective=True, tune_alpha=True, seed=None, batch=3, heartbeat=2,
                    grace_period=7)
    cmd = worker_command(cfg, worker_index=1)
    env = worker_environment(cfg)
    assert not any(str(tmp_path) in a for a in cmd)  # the URL (and any password in it) is not on the command line
    assert env[STORAGE_ENV] == "sqlite:///" + str(tmp_path / "s.db")
    monkeypatch.setenv(STORAGE_ENV, env[STORAGE_ENV])
    args = build_parser().parse_args(cmd[3:])
    (back,) = configs_from_args(args)
    assert signature(back) == signature(cfg) and back.name == cfg.name
    assert (back.batch, back.seed, back.trials, back.worker_index, back.heartbeat, back.grace_period) == \
        (3, None, 4, 1, 2, 7)
    assert args.worker_only and back.output is None and back.plots_dir is None
    from tuning.storage import resolve_storage_url

    assert resolve_storage_url(back.storage) == resolve_storage_url(cfg.storage)


# ----------------------------------------------------------------------------- holdout and output

def test_holdout_picks_the_best_on_held_out_seeds_and_the_file_is_what_the_benchmark_reads(tmp_path):
    from baselines.benchmark import default_policies
    from tuning.objective import TrialResult

    cfg = _tiny_cfg(tmp_path, controller="ipd", top=3)
    study = open_study(cfg)
    dists = spaces.search_space("ipd")
    for kp, v in ((5.0, 1.0), (10.0, 2.0), (20.0, 3.0), (40.0, 4.0)):  # training ranks kp = 5, 10, 20, 40
        study.add_trial(optuna.trial.create_trial(params={"kp": kp, "kd": 6.0, "omega0": 100.0}, distributions=dists,
                                                  value=v, user_attrs={"cost": v}))
    calls = []

    def fake_eval(ctrl, gains_list, *, spec, cost):  # held out: kp = 10 is best, kp = 40 is never tried
        calls.append((spec.use, [g["kp"] for g in gains_list]))
        out = []
        for g in gains_list:
            c = abs(g["kp"] - 10.0) + 0.5
            n = spec.episodes
            out.append(TrialResult(cost=c, tracking=c, chattering=0.0, episode_cost=np.full(n, c),
                                   rmse_pos=np.full(n, 0.01), rmse_phi=np.full(n, 0.01),
                                   chattering_index=np.full(n, 100.0), failed=np.zeros(n, bool),
                                   fail_time=np.full(n, np.nan)))
        return out

    entry = select_winner(study, cfg, evaluate_fn=fake_eval)
    assert calls[0] == ("tune_holdout", [5.0, 10.0, 20.0, 9.0])  # top 3 + the paper's gains, on held-out seeds
    assert entry["params"]["kp"] == 10.0 and entry["gains"] == {"kp": 10.0, "kd": 6.0, "omega0": 100.0, "alpha": 1.2}
    assert entry["seeds"]["holdout"][0] == 200_000 and entry["seeds"]["train"][0] == 100_000
    assert entry["paper"]["holdout"]["cost"] == pytest.approx(1.5)
    path = tmp_path / "out" / "tuned.json"
    write_tuned_gains(path, "ipd", entry)
    write_tuned_gains(path, "smc", {**entry, "gains": dict(spaces.PAPER_GAINS["smc"], k=2.0)})
    data = json.loads(path.read_text())
    assert set(data["controllers"]) == {"ipd", "smc"}  # merged, not overwritten
    for key in ("objective", "seeds", "study", "versions", "git_revision", "git_dirty", "command"):
        assert key in data["controllers"]["ipd"]
    versions = data["controllers"]["ipd"]["versions"]
    assert versions["optuna"] == optuna.__version__ and versions["numpy"] == np.__version__
    assert {"numba", "gymnasium", "stable-baselines3", "torch"} <= set(versions)
    assert sorted(p.name for p in path.parent.iterdir()) == ["tuned.json"]  # no temporary or lock file left
    labels = {e.label: e for e in default_policies(tuned_file=path)}
    assert labels["iPD (tuned)"].info["gains"]["kp"] == 10.0 and "SMC (tuned)" in labels


def test_multi_objective_study_plots_and_exports_the_pareto_front(tmp_path):
    argv = ["--controller", "ipdsmc", "--multi-objective", "--trials", "4", "--batch", "4", "--storage",
            str(tmp_path / "s.db"), "--plots-dir", str(tmp_path / "plots"), *TINY]
    assert main(argv) == 0
    st = optuna.load_study(study_name="ipdsmc-mo", storage=_url(tmp_path))
    assert len(st.directions) == 2 and st.metric_names == ["tracking", "chattering"]
    out = tmp_path / "plots" / "ipdsmc-mo"
    for name in ("pareto.png", "history_tracking.png", "history_chattering.png", "slice.png", "pareto.csv"):
        assert (out / name).stat().st_size > 0, name
    pareto = json.loads((out / "pareto.json").read_text())
    assert pareto["versions"]["optuna"] == optuna.__version__ and "git_revision" in pareto and pareto["command"]
    front = pareto["trials"]
    assert {t["trial"] for t in front} == {t.number for t in st.best_trials}
    assert not (tmp_path / "tuned.json").exists()  # multi-objective writes gains only with --output
    assert export_pareto(st, tmp_path / "again")[0].read_text().startswith("trial,tracking,chattering")


def test_single_objective_cli_writes_gains_and_plots(tmp_path):
    out = tmp_path / "tuned.json"
    argv = ["--controller", "ipdsmc", "--trials", "3", "--batch", "3", "--storage", str(tmp_path / "s.db"),
            "--output", str(out), "--plots-dir", str(tmp_path / "plots"), *TINY]
    assert main(argv) == 0
    entry = json.loads(out.read_text())["controllers"]["ipdsmc"]
    assert entry["study"]["name"] == "ipdsmc" and len(entry["seeds"]["holdout"]) == 2
    assert entry["command"] == "mecanum-tune " + " ".join(argv) and isinstance(entry["git_dirty"], bool)
    assert set(entry["gains"]) == set(spaces.PAPER_GAINS["ipdsmc"])
    for name in ("history.png", "slice.png", "importances.png"):
        assert (tmp_path / "plots" / "ipdsmc" / name).stat().st_size > 0, name


def test_committed_tuned_gains_load_in_the_benchmark():
    from baselines import make_policy
    from baselines.benchmark import default_policies
    from baselines.gains import SHIPPED_TUNED_GAINS as TUNED_GAINS_FILE

    if not Path(TUNED_GAINS_FILE).is_file():
        pytest.skip("results/tuned_gains.json has not been produced (docs/tuning.md)")
    data = json.loads(Path(TUNED_GAINS_FILE).read_text())
    assert set(data["controllers"]) == set(spaces.CONTROLLERS)
    for name, entry in data["controllers"].items():
        make_policy(name, **entry["gains"])
        assert entry["objective"]["holdout"]["cost"] > 0 and entry["paper"]["holdout"]["cost"] > 0
        assert entry["objective"]["holdout"]["n_episodes"] == len(entry["seeds"]["holdout"])
        if name != "ipdsmc_boost":  # the three controllers' gains: the same budget
            assert entry["study"]["trials_target"] == data["controllers"]["ipdsmc"]["study"]["trials_target"]
    # the boost's own budget (300 trials of 4 parameters) is stated in the benchmark's budget table
    assert data["controllers"]["ipdsmc_boost"]["study"]["trials_target"] >= data["controllers"]["ipdsmc"]["study"][
        "trials_target"]
    labels = [e.label for e in default_policies()]
    assert {"iPD (tuned)", "SMC (tuned)", "iPDSMC (tuned)", "iPDSMC (tuned) + tuned constant"} <= set(labels)


def test_open_storage_accepts_a_path_but_creates_no_folder(tmp_path):
    s = open_storage(str(tmp_path / "x.db"))
    assert isinstance(s, optuna.storages.RDBStorage) and (tmp_path / "x.db").exists()
    with pytest.raises(TuneError, match="does not exist"):
        open_storage(str(tmp_path / "deep" / "x.db"))
    assert not (tmp_path / "deep").exists()


def test_a_study_refuses_to_resume_under_other_simulation_or_controller_code(tmp_path, monkeypatch, capsys):
    """The signature holds the source hash of mecanum_env and baselines: 4 trials under one code version
    and a resume after an edit (here the hash that an edit of RobotParams.mass gives) are refused, one line."""
    from baselines.benchmark import resume
    from tuning.config import SIGNATURE_KEY

    argv = ["--controller", "ipd", "--trials", "2", "--batch", "2", "--study-name", "mine", "--storage",
            str(tmp_path / "s.db"), "--no-holdout", "--no-plots", *TINY]
    assert main(argv) == 0
    cfg = _tiny_cfg(tmp_path, controller="ipd", study_name="mine")
    from tuning.study import stored_signature

    storage = open_storage(cfg.storage)
    study = open_study(cfg, storage)
    assert stored_signature(study, storage)["code"] == resume.code_version()
    assert SIGNATURE_KEY not in study.user_attrs  # `optuna studies` prints user attributes; it is long
    monkeypatch.setattr(resume, "code_version", lambda extra=(): "0123456789abcdef")
    with pytest.raises(TuneError, match="other simulation or controller code"):
        open_study(cfg)
    assert main([*argv[:3], "4", *argv[4:]]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other simulation or controller code" in err[0] and "--study-name" in err[0]
    st = optuna.load_study(study_name="mine", storage=_url(tmp_path))
    assert len([t for t in st.trials if t.state.name == "COMPLETE"]) == 2  # nothing was added


def test_the_code_hash_follows_an_edit_of_a_source_file(tmp_path, monkeypatch):
    """The hash the signature records is over the package's real files: an edit changes it."""
    from baselines.benchmark import resume

    pkg = tmp_path / "fakesim"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "params.py").write_text("MASS = 2.4\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    before = resume._package_hash("fakesim")
    resume._package_hash.cache_clear()
    (pkg / "params.py").write_text("MASS = 2.5\n")
    after = resume._package_hash("fakesim")
    resume._package_hash.cache_clear()
    assert before and after and before != after
