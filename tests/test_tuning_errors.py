"""Bad inputs to ``mecanum-tune`` and to the tuning library: each one a one-line error naming the
parameter, exit status 2, before any work, and no file left behind (no empty SQLite file, no folder).

Two tables: :data:`CLI_CASES` (argument lists, run in a scratch folder as the current directory, so
that a default path would show up there) and :data:`LIB_CASES` (library calls).
"""

from __future__ import annotations

import math
from pathlib import Path

import optuna
import pytest

from tuning import spaces
from tuning.cli import main
from tuning.config import TuneConfig, TuneError
from tuning.export import export_pareto
from tuning.gainsfile import check_output, write_tuned_gains
from tuning.objective import CostSpec, EvalSpec, evaluate
from tuning.storage import open_storage

optuna.logging.set_verbosity(optuna.logging.WARNING)

#: (arguments, text the message must hold); ``{tmp}`` is the scratch folder with the fixtures below.
CLI_CASES: list[tuple[list[str], str]] = [
    (["--seed", "-5"], "--seed"),
    (["--seed", "abc"], "--seed"),
    (["--seed", "1.5"], "--seed"),
    (["--seed", "4294967296"], "--seed"),
    (["--seed", "4294967295", "--workers", "2"], "--seed"),
    (["--worker-index", "-3"], "--worker-index"),
    (["--worker-index", "x"], "--worker-index"),
    (["--worker-index", "99999999"], "--worker-index"),
    (["--dt", "0.5"], "--dt"),
    (["--dt", "0"], "--dt"),
    (["--dt", "-1"], "--dt"),
    (["--dt", "nan"], "--dt"),
    (["--dt", "inf"], "--dt"),
    (["--dt", "abc"], "--dt"),
    (["--duration", "0"], "--duration"),
    (["--duration", "-3"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "1e9"], "--duration"),
    (["--duration", "0.0005"], "--dt"),
    (["--report-every", "0"], "--report-every"),
    (["--report-every", "-1"], "--report-every"),
    (["--episodes", "0"], "--episodes"),
    (["--episodes", "-2"], "--episodes"),
    (["--episodes", "2.5"], "--episodes"),
    (["--episodes", "1000000"], "--episodes"),
    (["--trials", "0"], "--trials"),
    (["--trials", "-1"], "--trials"),
    (["--trials", "x"], "--trials"),
    (["--trials"], "--trials"),
    (["--batch", "0"], "--batch"),
    (["--batch", "10000", "--episodes", "100"], "--batch x --episodes"),
    (["--workers", "0"], "--workers"),
    (["--workers", "1000"], "--workers"),
    (["--chatter-weight", "-1"], "--chatter-weight"),
    (["--chatter-weight", "nan"], "--chatter-weight"),
    (["--chatter-weight", "inf"], "--chatter-weight"),
    (["--top", "0"], "--top"),
    (["--holdout-episodes", "0"], "--holdout-episodes"),
    (["--top", "1000", "--holdout-episodes", "1000"], "--holdout-episodes"),
    (["--controller", "foo"], "--controller"),
    (["--pruner", "foo"], "--pruner"),
    (["--heartbeat", "0"], "--heartbeat"),
    (["--grace-period", "1"], "--grace-period"),
    (["--heartbeat", "10", "--grace-period", "5"], "--grace-period"),
    (["--study-name", ""], "--study-name"),
    (["--study-name", " padded"], "--study-name"),
    (["--study-name", "../../x"], "--study-name"),  # its plots went outside --plots-dir
    (["--study-name", ".."], "--study-name"),
    (["--study-name", "x" * 256], "--study-name must be at most 255 bytes"),  # failed in the plotting after the study
    (["--study-name", "é" * 128], "--study-name must be at most 255 bytes"),  # 256 bytes in UTF-8
    (["--study-name", "x" * 505, "--no-plots"], "--study-name"),
    (["--study-name", "x" * 504, "--controller", "all", "--no-plots"], "--study-name"),  # the -<controller> suffix
    (["--storage", "not-a-url"], "--storage"),
    (["--storage", "nosuchdb://host/x"], "--storage"),
    (["--storage", "sqlite://"], "--storage"),
    (["--storage", "sqlite:///:memory:"], "--storage"),
    (["--storage", "sqlite:////proc/x/y.db"], "--storage"),
    (["--storage", "{tmp}/missing/s.db"], "does not exist"),
    (["--storage", "{tmp}/adir.db"], "not a file"),
    (["--storage", "{tmp}/garbage.db"], "--storage"),
    (["--storage", "{tmp}/afile/s.db"], "--storage"),
    (["--storage", "postgresql://me:s3cret@127.0.0.1:1/db"], "127.0.0.1:1"),
    (["--output", "/proc/x/t.json"], "--output"),
    (["--output", "{tmp}"], "--output"),
    (["--output", "{tmp}/corrupt.json"], "corrupt.json"),
    (["--output", "{tmp}/list.json"], "list.json"),
    (["--output", "{tmp}/digits.json"], "401 digits"),  # tampered files: read with baselines.io.read_json's limits
    (["--output", "{tmp}/nested.json"], "nested too deeply"),
    (["--output", "{tmp}/" + "x" * 300 + ".json"], "--output"),  # names too long for the file system
    (["--storage", "{tmp}/" + "x" * 300 + ".db"], "--storage"),  # (an OSError, exit 1, before: after the parse)
    (["--output", "{tmp}/afile/t.json"], "--output"),
    (["--output", ""], "--output"),
    (["--multi-objective", "--output", "/proc/t.json"], "--output"),
    (["--plots-dir", "/proc/x"], "--plots-dir"),
    (["--plots-dir", "{tmp}/afile"], "--plots-dir"),
    (["--bogus"], "--bogus"),
]


def _fixtures(tmp: Path) -> None:
    (tmp / "adir.db").mkdir()
    (tmp / "garbage.db").write_text("not a database\n")
    (tmp / "afile").write_text("a file, not a folder\n")
    (tmp / "corrupt.json").write_text("{")
    (tmp / "list.json").write_text("[1, 2]\n")
    (tmp / "digits.json").write_text('{"controllers": {"ipd": {"gains": {"kp": %s}}}}' % ("9" * 401))
    (tmp / "nested.json").write_text("[" * 100_000 + "]" * 100_000)


def _snapshot(tmp: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(tmp)): (p.read_bytes() if p.is_file() else None) for p in sorted(tmp.rglob("*"))}


@pytest.mark.parametrize("args, named", CLI_CASES, ids=[" ".join(a) or "empty" for a, _ in CLI_CASES])
def test_bad_cli_input_is_one_line_naming_it_exit_2_and_leaves_nothing(args, named, tmp_path, monkeypatch, capsys):
    _fixtures(tmp_path)
    monkeypatch.chdir(tmp_path)  # a default output path would land here
    before = _snapshot(tmp_path)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args] + ["--no-progress"]
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2 and len(lines) == 1, err
    assert lines[0].startswith("mecanum-tune: error:") and named in lines[0], lines[0]
    assert "s3cret" not in err and "Traceback" not in err
    assert _snapshot(tmp_path) == before  # no SQLite file, no runs/ folder, fixtures untouched


def test_the_command_line_and_the_library_take_the_same_study_names():
    """--study-name's limit is TuneConfig's (it was 500 characters against 504)."""
    from tuning.arguments import build_parser
    from tuning.cli import configs_from_args
    from tuning.config import MAX_STUDY_NAME

    name = "x" * MAX_STUDY_NAME
    args = build_parser().parse_args(["--controller", "ipd", "--study-name", name, "--no-plots"])
    assert [c.name for c in configs_from_args(args)] == [name]


def _single_objective_study() -> optuna.Study:
    study = optuna.create_study()
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=1)
    return study


#: (call, text the one-line message must hold)
LIB_CASES: list[tuple[str, object, str]] = [
    ("controller", lambda t: TuneConfig(controller="x"), "controller"),
    ("trials 0", lambda t: TuneConfig(trials=0), "trials"),
    ("trials bool", lambda t: TuneConfig(trials=True), "trials"),
    ("trials float", lambda t: TuneConfig(trials=1.5), "trials"),
    ("batch", lambda t: TuneConfig(batch=0), "batch"),
    ("workers", lambda t: TuneConfig(workers=0), "workers"),
    ("top", lambda t: TuneConfig(top=0), "top"),
    ("holdout", lambda t: TuneConfig(holdout_episodes=0), "holdout_episodes"),
    ("seed -1", lambda t: TuneConfig(seed=-1), "seed"),
    ("seed 2**32", lambda t: TuneConfig(seed=2**32), "seed"),
    ("worker_index", lambda t: TuneConfig(worker_index=-1), "worker_index"),
    ("heartbeat", lambda t: TuneConfig(heartbeat=0), "heartbeat"),
    ("grace", lambda t: TuneConfig(heartbeat=5, grace_period=5), "grace_period"),
    ("pruner", lambda t: TuneConfig(pruner="x"), "pruner"),
    ("study_name", lambda t: TuneConfig(study_name=""), "study_name"),
    # wrong types: TypeError, AttributeError or OverflowError tracebacks before
    ("study_name int", lambda t: TuneConfig(study_name=5), "study_name"),
    ("study_name bytes", lambda t: TuneConfig(study_name=b"ipd"), "study_name"),
    ("output int", lambda t: TuneConfig(output=5), "output"),
    ("plots_dir list", lambda t: TuneConfig(plots_dir=["a"]), "plots_dir"),
    ("duration 401 digits", lambda t: EvalSpec(duration=10**400), "duration"),
    ("use list", lambda t: EvalSpec(use=["tune"]), "seed use"),
    ("chatter_weight 401 digits", lambda t: CostSpec(chatter_weight=10**400), "chatter_weight"),
    ("eval type", lambda t: TuneConfig(eval="x"), "eval"),
    ("robots", lambda t: TuneConfig(batch=10_000, eval=EvalSpec(episodes=100)), "batch x episodes"),
    ("episodes 0", lambda t: EvalSpec(episodes=0), "episodes"),
    ("episodes bool", lambda t: EvalSpec(episodes=True), "episodes"),
    ("duration", lambda t: EvalSpec(duration=-1.0), "duration"),
    ("duration nan", lambda t: EvalSpec(duration=math.nan), "duration"),
    ("dt", lambda t: EvalSpec(dt=0.5), "dt"),
    ("dt str", lambda t: EvalSpec(dt="a"), "dt"),
    ("dt > duration", lambda t: EvalSpec(duration=0.001, dt=0.01), "dt"),
    ("report_every", lambda t: EvalSpec(report_every=0.0), "report_every"),
    ("use", lambda t: EvalSpec(use="x"), "seed use"),
    ("options", lambda t: EvalSpec(options=5), "options"),
    ("chatter_weight", lambda t: CostSpec(chatter_weight=-1.0), "chatter_weight"),
    ("chatter_weight str", lambda t: CostSpec(chatter_weight="a"), "chatter_weight"),
    ("cvar_alpha", lambda t: CostSpec(cvar_alpha=0.0), "cvar_alpha"),
    ("cvar_weight", lambda t: CostSpec(cvar_weight=2.0), "cvar_weight"),
    ("position_scale", lambda t: CostSpec(position_scale=0.0), "position_scale"),
    ("no gains", lambda t: evaluate("ipd", []), "gains_list"),
    ("mixed gains", lambda t: evaluate("ipd", [{"kp": 1.0}, {"kd": 1.0}]), "gain set"),
    ("no seeds", lambda t: evaluate("ipd", [spaces.PAPER_GAINS["ipd"]], seeds=[]), "seeds"),
    ("storage", lambda t: open_storage("sqlite:////proc/x/y.db"), "--storage"),
    ("storage folder", lambda t: open_storage(str(t / "no" / "s.db")), "does not exist"),
    ("entry", lambda t: write_tuned_gains(t / "t.json", "ipd", {"no": 1}), "gains"),
    ("output dir", lambda t: check_output(t), "--output"),
    ("pareto", lambda t: export_pareto(_single_objective_study(), t), "one objective"),
    ("full_gains", lambda t: spaces.full_gains("ipd", {"zz": 1.0}), "unknown parameter"),
    ("space", lambda t: spaces.search_space("x"), "unknown controller"),
]


@pytest.mark.parametrize("call, named", [(c, n) for _, c, n in LIB_CASES], ids=[i for i, _, _ in LIB_CASES])
def test_bad_library_input_is_a_one_line_value_error_naming_it(call, named, tmp_path):
    before = _snapshot(tmp_path)
    with pytest.raises(ValueError) as exc:  # TuneError is a ValueError
        call(tmp_path)
    msg = str(exc.value)
    assert named in msg and "\n" not in msg, msg
    assert _snapshot(tmp_path) == before


def test_tune_error_is_a_value_error():
    assert issubclass(TuneError, ValueError)
