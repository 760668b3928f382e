"""``mecanum-train``: train a residual agent on top of iPDSMC (or plain RL) with Stable-Baselines3.

    mecanum-train                                  # SAC residual on the tuned base, into runs/train/
    mecanum-train --algo sac --steps 200000 --seed 0
    mecanum-train --mode direct                    # plain SAC on wheel torques, same budget
    python -m train --help

Every argument is checked before any work: a bad one is a one-line error naming it and its valid
range, exit status 2. The model and its JSON sidecar go to ``--out`` (default the git-ignored
``runs/train/``; the shipped models are written only by the reproduction commands of docs/rl.md,
which name ``--out train/models``). The training itself is :func:`train.run.train`.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from typing import Any

from baselines.cli_kit import Parser, number, path, usage_errors, write_errors

from .algo_table import algo_names, algo_spec
from .config import BASES, GATE_MODES, MODES, is_gains_file
from .run import DEFAULT_OUT, DEFAULT_STEPS, TRAIN_REWARD_WEIGHTS, TrainSettings, train

__all__ = ["DEFAULT_OUT", "DEFAULT_STEPS", "TrainSettings", "build_parser", "main", "settings_from_args", "train"]


def _ent_coef(text: str) -> str | float:
    if text == "auto" or text.startswith("auto_"):
        if text != "auto":
            number(float, 0, math.inf, low_open=True)(text[5:])
        return text
    try:
        return number(float, 0, math.inf, high_open=True)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be 'auto', 'auto_<init>' or a number >= 0, got {text!r}") from None


def _device(text: str) -> str:
    import torch as th

    try:
        th.device(text)
    except (RuntimeError, ValueError):
        raise argparse.ArgumentTypeError(f"must be a torch device such as cpu, cuda or cuda:0, got {text!r}") from None
    if text.startswith("cuda") and not th.cuda.is_available():
        raise argparse.ArgumentTypeError(f"must be an available torch device (no CUDA here), got {text!r}")
    return text


_INF = math.inf
_POS = number(float, 0, _INF, low_open=True, high_open=True)
_NONNEG = number(float, 0, _INF, high_open=True)


def build_parser() -> argparse.ArgumentParser:
    """The ``mecanum-train`` argument parser (every type checks its range)."""
    d = TrainSettings()
    ap = Parser(prog="mecanum-train", description=__doc__.split("\n\n")[0])
    a = ap.add_argument
    a("--algo", choices=list(algo_names()), default=d.algo)
    a("--mode", choices=list(MODES), default=d.mode,
      help="residual on iPDSMC, or plain RL on wheel torques (from scratch)")
    a("--steps", type=number(int, 1, 100_000_000), default=d.steps, help="agent transitions (summed over envs)")
    a("--seed", type=number(int, 0, 99), default=d.seed, help="torch, numpy and the training rows")
    a("--n-envs", type=number(int, 1, 1000), default=d.n_envs, help="robots simulated as one batch")
    a("--agent-hz", type=number(float, 0, 1000, low_open=True), default=d.agent_hz,
      help="agent decision rate [Hz] (plant: 1 kHz; 1000/agent-hz must be an integer)")
    a("--budget", type=_POS, default=d.budget_xy, help="residual budget of the lateral/forward axes [N·m per wheel]")
    a("--budget-yaw", type=_POS, default=d.budget_yaw, help="residual budget of the yaw axis [N·m]")
    a("--torque-scale", type=_POS, default=d.torque_scale, help="direct mode: torque of a=±1 [N·m]")
    a("--duration", type=number(float, 0, 600, low_open=True), default=d.duration,
      help="training episode length [s]")
    a("--base", choices=list(BASES), default=d.base,
      help="the base controller of the residual: ipdsmc, or ipdsmc_boost (iPDSMC with the held reaching boost, "
           "the residual's no-learning row; use it with --gate-mode boost)")
    a("--base-gains", default=d.base_gains,
      help="gains of the base (residual mode): auto (the shipped tuned gains if present), paper, tuned, "
           "or a tuned-gains file; direct mode always uses the paper's observer")
    a("--net-arch", type=number(int, 1, 4096), nargs="+", default=list(d.net_arch), help="hidden layers")
    a("--init-std", type=number(float, 0, 1, low_open=True), default=d.init_std,
      help="initial exploration std (residual)")
    a("--warmup", choices=["policy", "uniform"], default=None,
      help="warm-up actions (default: policy for residual, uniform for direct)")
    a("--actor-delay", type=number(int, 0, 100_000_000), default=None,
      help="gradient steps before the actor learns (SAC/TD3; default 3000 residual, 0 direct)")
    a("--reward-scale", type=_POS, default=d.reward_scale)
    a("--reward-floor", type=number(float, -1e6, 0, high_open=True), default=d.reward_floor)
    a("--residual-penalty", type=_NONNEG, default=d.residual_penalty, help="weight of mean(a²) in the reward")
    a("--log-weight", type=_NONNEG, default=d.log_weight,
      help="weight of the logarithmic tracking term log(1+|e|/1 mm) + log(1+|e_phi|/1 mrad) in the reward")
    a("--vanishing", action="store_true",
      help="SAC residual: actor mean minus its value at zero tracking error (zero error => zero residual)")
    a("--gate", type=_NONNEG, default=d.gate,
      help="fade the residual out near the base's sliding surface: scale min(1, |s|/gate) [m/s, rad/s] (0: off)")
    a("--gate-mode", choices=list(GATE_MODES), default=d.gate_mode,
      help="fade: the gate above; signed: the residual times clip(s/gate, -1, 1), s held at the agent's decision "
           "(the action is a gain on the sliding variable; zero error => zero residual); reaching: signed with "
           "the action clipped to [0, 1] (a nonnegative gain: the residual only pushes toward the surface); "
           "signed and reaching need --gate > 0; boost (with --base ipdsmc_boost): the action scales the base's "
           "own boost by 1 + a (a = 0 is the fixed row bit for bit; --budget, --budget-yaw and --gate unused)")
    a("--boost-range", type=number(float, 0, 100, low_open=True), default=d.boost_range,
      help="gate mode boost: the total factor on the fixed boost is max(floor, 1 + boost_range·a) (1: 0..2)")
    a("--boost-floor", type=number(float, 0, 1), default=d.boost_floor,
      help="gate mode boost: the lowest total factor, [0, 1] (1: the residual only adds to the fixed boost)")
    a("--effort-weight", type=_NONNEG, default=None,
      help="the env reward's effort weight during training (env default 0.01; 0: no effort penalty, which "
           "otherwise prices the extra torque of a reaching boost in the transient)")
    a("--heading-weight", type=_NONNEG, default=TRAIN_REWARD_WEIGHTS["heading"],
      help="the env reward's heading weight during training [1/rad²] (env default 10)")
    a("--lr", type=number(float, 0, 1, low_open=True), default=None, help="learning rate")
    a("--gamma", type=number(float, 0, 1, low_open=True, high_open=True), default=None, help="discount")
    a("--batch-size", type=number(int, 1, 1_000_000), default=None)
    a("--buffer-size", type=number(int, 1, 100_000_000), default=None, help="SAC/TD3 replay buffer")
    a("--learning-starts", type=number(int, 0, 100_000_000), default=None)
    a("--gradient-steps", type=number(int, 1, 1000), default=None, help="SAC/TD3 updates per batch step of n-envs")
    a("--n-steps", type=number(int, 1, 1_000_000), default=None, help="PPO: steps per robot per rollout")
    a("--n-epochs", type=number(int, 1, 1000), default=None, help="PPO: passes over each rollout")
    a("--ent-coef", type=_ent_coef, default=None, help="SAC entropy coefficient (auto, auto_0.1, 0.01)")
    a("--eval-freq", type=number(int, 0, 100_000_000), default=d.eval_freq,
      help="steps between evaluations (0: only at the end)")
    a("--eval-episodes", type=number(int, 0, 1000), default=d.eval_episodes, help="held-out episodes (0: none)")
    a("--eval-duration", type=number(float, 0, 600, low_open=True), default=d.eval_duration,
      help="evaluation episode length [s]")
    a("--checkpoint-freq", type=number(int, 0, 100_000_000), default=d.checkpoint_freq,
      help="steps between checkpoints (0: none)")
    a("--name", default=None, help="model name (default residual_<algo> / <algo>_scratch)")
    a("--out", type=path, default=d.out, help="where the final model and its JSON sidecar go")
    a("--log-dir", type=path, default=d.log_dir, help="<log-dir>/<name>/: checkpoints, best model, TensorBoard")
    a("--no-tensorboard", action="store_true")
    a("--no-progress", action="store_true", help="no progress bar")
    a("--threads", type=number(int, 0, 256), default=1, help="torch threads (0: torch's default)")
    a("--device", type=_device, default=d.device, help="torch device")
    a("-v", "--verbose", type=number(int, 0, 2), default=0)
    return ap


def _reward_weights(args: argparse.Namespace) -> dict[str, float]:
    """The env reward's weights of a run: the heading weight, and the effort weight where given."""
    weights = {"heading": args.heading_weight}
    if args.effort_weight is not None:
        weights["effort"] = args.effort_weight
    return weights


def settings_from_args(args: argparse.Namespace) -> TrainSettings:
    """The :class:`~train.run.TrainSettings` of parsed arguments."""
    hp: dict[str, Any] = {}
    for flag, key in (("lr", "learning_rate"), ("gamma", "gamma"), ("batch_size", "batch_size"),
                      ("buffer_size", "buffer_size"), ("learning_starts", "learning_starts"),
                      ("gradient_steps", "gradient_steps"), ("ent_coef", "ent_coef"), ("n_steps", "n_steps"),
                      ("n_epochs", "n_epochs")):
        v = getattr(args, flag)
        if v is not None:
            hp[key] = v
    hp = {k: v for k, v in hp.items() if k in algo_spec(args.algo).hyperparams}  # flags of other algorithms
    return TrainSettings(algo=args.algo, mode=args.mode, steps=args.steps, seed=args.seed, n_envs=args.n_envs,
                         base=args.base, agent_hz=args.agent_hz, budget_xy=args.budget, budget_yaw=args.budget_yaw,
                         torque_scale=args.torque_scale, duration=args.duration, base_gains=args.base_gains,
                         net_arch=tuple(args.net_arch), init_std=args.init_std, warmup=args.warmup,
                         actor_delay=args.actor_delay, reward_scale=args.reward_scale, reward_floor=args.reward_floor,
                         residual_penalty=args.residual_penalty, log_weight=args.log_weight, vanishing=args.vanishing,
                         gate=args.gate, gate_mode=args.gate_mode, boost_range=args.boost_range,
                         boost_floor=args.boost_floor, reward_weights=_reward_weights(args), hyperparams=hp,
                         eval_freq=args.eval_freq, eval_episodes=args.eval_episodes, eval_duration=args.eval_duration,
                         checkpoint_freq=args.checkpoint_freq, name=args.name, out=args.out, log_dir=args.log_dir,
                         tensorboard=not args.no_tensorboard, progress_bar=not args.no_progress, print_eval=True,
                         device=args.device, verbose=args.verbose)


def _check(ap: argparse.ArgumentParser, args: argparse.Namespace, s: TrainSettings) -> None:
    """Cross-argument checks and the output folders, before any training (``ap.error`` on failure)."""
    from baselines.io import check_writable_dir

    from .run import agent_config

    if s.vanishing and not (s.algo == "sac" and s.mode == "residual"):
        ap.error(f"argument --vanishing: needs --algo sac and --mode residual, got --algo {s.algo} --mode {s.mode}")
    if s.name is not None and (not s.name or "/" in s.name or s.name.startswith(".") or len(s.name) > 100
                               or not s.name.isprintable()):
        ap.error(f"argument --name: must be a plain file name of at most 100 printable characters, got {s.name[:120]!r}")
    if s.mode == "residual" and args.base_gains not in ("auto", "paper", "tuned"):
        if not is_gains_file(args.base_gains):
            ap.error(f"argument --base-gains: must be auto, paper, tuned or an existing file, got "
                     f"{args.base_gains[:120]!r}")
    with usage_errors(ap, prefix="invalid settings: "):
        agent_config(s)
    with usage_errors(ap, prefix="argument "):  # nothing is created by these checks
        for flag, folder in (("--out", s.out), ("--log-dir", s.log_dir)):
            if folder is not None:
                check_writable_dir(folder, name=flag)


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``mecanum-train``."""
    ap = build_parser()
    args = ap.parse_args(argv)
    s = settings_from_args(args)
    _check(ap, args, s)
    import torch as th

    if args.threads:
        th.set_num_threads(int(args.threads))
    argv_list = list(sys.argv[1:] if argv is None else argv)
    from baselines.io import mask_secrets, shell_words

    command = shell_words(["mecanum-train", *map(mask_secrets, argv_list)])
    with write_errors(ap), usage_errors(ap):
        _, meta, path = train(s, command=command)
    c = meta["cost"]
    from .policy import benchmark_label

    print(f"saved {path} (+ {path.with_suffix('.json').name}); its row in mecanum-bench --model {path}: "
          f"{benchmark_label(path)!r}")
    print(f"{meta['training']['steps']} steps in {c['wall_s']:.0f} s = {c['steps_per_s']:.0f} steps/s; "
          f"env {c['env_share']:.0%}, evaluation {c['eval_s']:.0f} s")
    hist = meta["eval"]["history"]
    if hist:
        h = hist[-1]
        print(f"held-out: RMSE pos {h['rmse_pos_mm']:.2f} mm (iPDSMC {h['ipdsmc_rmse_pos_mm']:.2f} mm, "
              f"paired diff {h['d_rmse_pos_vs_ipdsmc_mm']:+.2f} mm), fail {h['fail_rate']:.0%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
