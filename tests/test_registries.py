"""The registries: a controller is its module plus one registration, an algorithm one table entry.

A toy controller registered through the public function must show in every tool that lists
controllers (make_policy, mecanum-bench's rows, sim-to-sim, mecanum-tune, mecanum-render, the
tuned-gains file, the paper's figures), and be gone again once unregistered.
"""

import json

import numpy as np
import pytest

from baselines.controller_registry import (ControllerSpec, controller_names, controller_spec, register_controller,
                                           resolve, unregister_controller)
from baselines.controllers import Controller
from mecanum_env.validation import check_number


class ToyController(Controller):
    """A proportional law on the x error, the same torque on every wheel (a test-local controller)."""

    name = "toy"

    def __init__(self, *, kp: object, dt: float, max_torque: float) -> None:
        super().__init__(dt=dt, max_torque=max_torque)
        self.kp = check_number("kp", kp, 0.0, 1e3, low_open=True)

    @property
    def gains(self) -> dict[str, object]:
        return {"kp": self.kp}

    def _control(self, obs: np.ndarray) -> np.ndarray:
        e, _ = self.errors(obs)
        return np.repeat(self.kp * e[:, :1], 4, axis=1)


def _toy_suggest(trial, *, tune_alpha=False):
    del tune_alpha
    return {"kp": trial.suggest_float("kp", 0.1, 100.0, log=True)}


@pytest.fixture
def toy():
    """The toy registered (its search space from tuning), unregistered afterwards whatever happens."""
    from tuning.spaces import SearchSpace

    spec = register_controller(ControllerSpec(
        "toy", ToyController, {"kp": 2.0}, label="toy", color="tab:pink", paper_row="toy (paper)",
        tuned_row="toy (tuned)", search_space=SearchSpace(_toy_suggest, slice_params=("kp",))))
    try:
        yield spec
    finally:
        unregister_controller("toy")
    assert "toy" not in controller_names()


def test_the_toy_is_a_policy(toy):
    from baselines import CONTROLLERS, PAPER_GAINS, make_policy

    assert "toy" in CONTROLLERS and PAPER_GAINS["toy"] == {"kp": 2.0}
    policy = make_policy("toy", kp=3.0)
    act, _ = policy.predict(np.zeros((2, 19)))
    assert act.shape == (2, 4) and policy.controller.gains == {"kp": 3.0}
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['omega0'\] for 'toy'"):
        make_policy("toy", omega0=1.0)
    with pytest.raises(ValueError, match="geometry must be None"):
        from baselines.allocation import Geometry

        make_policy("toy", geometry=Geometry())


def test_the_toy_is_a_benchmark_row_and_a_tuned_row(toy, tmp_path):
    from baselines.benchmark.cli import main as bench_main
    from baselines.benchmark.policies import PAPER_LABELS, TUNED_LABELS, default_policies, select_policies

    assert PAPER_LABELS["toy"] == "toy (paper)" and TUNED_LABELS["toy"] == "toy (tuned)"
    tuned = tmp_path / "tuned.json"
    tuned.write_text(json.dumps({"controllers": {"toy": {"gains": {"kp": 5.0}}}}), encoding="utf-8")
    rows = select_policies(default_policies(tuned_file=tuned), ["toy"])
    assert [(r.label, r.info["gains"]) for r in rows] == [("toy (paper)", {"kp": 2.0}), ("toy (tuned)", {"kp": 5.0})]
    assert rows[1].make(1e-3, {}).controller.gains == {"kp": 5.0}
    # the command line runs it (one short episode per paper scenario)
    out = tmp_path / "bench"
    code = bench_main(["--policies", "toy (paper)", "--suites", "paper", "--seeds", "1", "--duration", "0.02",
                       "--no-tuned", "--model", "--no-plots", "--no-progress", "--jobs", "1", "--out", str(out)])
    assert code == 0 and "| toy (paper) |" in (out / "benchmark.md").read_text(encoding="utf-8")


def test_the_toy_is_in_sim2sim_tune_and_render(toy, tmp_path, capsys):
    from baselines.paper.figures import _color, _label
    from baselines.render_cli import main as render_main
    from baselines.render_cli import renderable_controllers
    from baselines.sim2sim import scripted_entries
    from tuning import spaces
    from tuning.cli import build_parser, configs_from_args

    assert "toy (paper)" in [e.label for e in scripted_entries(tuned_file=None)]
    args = build_parser().parse_args(["--controller", "toy", "--storage", str(tmp_path / "s.db")])
    assert [c.controller for c in configs_from_args(args)] == ["toy"]
    assert "toy" in spaces.CONTROLLERS and spaces.slice_params("toy") == ("kp",)
    assert spaces.paper_params("toy") == {"kp": 2.0} and spaces.full_gains("toy", {"kp": 4}) == {"kp": 4.0}
    assert "toy" in renderable_controllers() and (_label("toy"), _color("toy")) == ("toy", "tab:pink")
    with pytest.raises(SystemExit):
        render_main(["--help"])
    assert "'toy'" in capsys.readouterr().out
    gif = tmp_path / "toy.gif"
    assert render_main(["--policy", "toy", "--duration", "0.08", "--fps", "25", "--out", str(gif)]) == 0
    assert gif.stat().st_size > 0


def test_unregistered_names_and_references_are_one_line_errors():
    with pytest.raises(ValueError, match=r"unknown controller 'nope'; valid: \['ipd', 'smc', 'ipdsmc'"):
        controller_spec("nope")
    with pytest.raises(ValueError, match="already registered"):
        register_controller(ControllerSpec("ipd", ToyController, {"kp": 1.0}))
    with pytest.raises(ValueError, match="row label"):
        register_controller(ControllerSpec("ipd2", ToyController, {"kp": 1.0}, paper_row="iPD (paper)"))
    assert "ipd2" not in controller_names()
    with pytest.raises(ValueError, match="module:attribute"):
        resolve("baselines.controllers.IPD")
    with pytest.raises(ValueError, match="cannot resolve"):
        resolve("baselines.controllers:Nope")
    from tuning import spaces

    with pytest.raises(ValueError, match="tunable"):
        spaces.search_space("computed_torque")  # registered, but without a search space


def test_the_built_in_specs_resolve_and_baselines_names_tuning_only_by_reference():
    from baselines.controllers import IPDSMC
    from tuning.spaces import IPDSMC_SPACE, SearchSpace

    assert controller_spec("ipdsmc").controller_class is IPDSMC and controller_spec("ipdsmc").space is IPDSMC_SPACE
    assert all(isinstance(controller_spec(n).space, SearchSpace)
               for n in controller_names(lambda s: s.search_space is not None))


def test_a_registered_algorithm_is_a_train_choice():
    from train.algo_table import ALGOS, AlgoSpec, register_algo, unregister_algo
    from train.cli import build_parser

    assert build_parser().parse_args(["--algo", "ppo"]).algo == "ppo"
    register_algo(AlgoSpec("toy_algo", "stable_baselines3:A2C", "train.algos:build_ppo", "train.algos:zero_init_ppo",
                           {"learning_rate": 1e-3}, off_policy=False, activation="tanh",
                           hidden_prefix="mlp_extractor.policy_net", output_layer="action_net", squash=False))
    try:
        assert build_parser().parse_args(["--algo", "toy_algo"]).algo == "toy_algo"
    finally:
        unregister_algo("toy_algo")
    assert "toy_algo" not in ALGOS


def test_both_registries_refuse_what_is_not_their_spec_and_a_taken_name():
    """register_algo and register_controller keep the same rules: a spec of their type, a free name."""
    from baselines.controller_registry import controller_spec, register_controller
    from train.algo_table import ALGOS, algo_spec, register_algo

    for register, taken in ((register_algo, algo_spec("ppo")), (register_controller, controller_spec("ipd"))):
        with pytest.raises(ValueError, match="spec must be"):
            register({"name": "x"})
        with pytest.raises(ValueError, match="already registered"):
            register(taken)
    assert list(ALGOS).count("ppo") == 1


def test_train_flags_reach_only_the_algorithms_that_take_them():
    from train.cli import build_parser, settings_from_args

    ppo = settings_from_args(build_parser().parse_args(["--algo", "ppo", "--n-steps", "64", "--buffer-size", "9"]))
    sac = settings_from_args(build_parser().parse_args(["--algo", "sac", "--n-steps", "64", "--buffer-size", "9"]))
    assert ppo.hyperparams == {"n_steps": 64} and sac.hyperparams == {"buffer_size": 9}


def test_es_models_are_read_from_the_table_but_not_offered_to_mecanum_train():
    from train.algo_table import ALGOS, algo_names
    from train.cli import build_parser

    assert ALGOS["es"].hidden_prefix == ALGOS["ppo"].hidden_prefix and "es" not in algo_names()
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--algo", "es"])
