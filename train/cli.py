"""``mecanum-train``: train a residual agent on top of iPDSMC (or plain RL) with Stable-Baselines3.

    mecanum-train                                  # SAC residual, the shipped model's settings
    mecanum-train --algo sac --steps 200000 --seed 0
    mecanum-train --mode direct --name sac_scratch # plain SAC on wheel torques, same budget
    mecanum-train --algo td3 | --algo ppo
    python -m train --help

Trains on the randomised training distribution (:data:`baselines.suites.TRAIN_OPTIONS`, training
seeds) with ``--n-envs`` robots in one batch, evaluates on held-out seeds every ``--eval-freq``
steps (tracking metrics, logged and printed), checkpoints under ``<log-dir>/<name>/``, and writes the
final model to ``<out>/<name>.zip`` with its config ``<out>/<name>.json`` (what the benchmark
loads: ``mecanum-bench --model <out>/<name>.zip``; by default it picks up every model in
train/models/). No normalisation statistics are needed: the observation has fixed scales.
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["DEFAULT_STEPS", "MODELS_DIR", "TrainSettings", "main", "train"]

MODELS_DIR = Path(__file__).resolve().parent / "models"
#: The env's reward weights during training: the heading weight raised from 10 to 100 1/rad², so that
#: 1 mrad costs what 1 mm costs (with the env's default the agent traded heading for position).
TRAIN_REWARD_WEIGHTS: dict[str, float] = {"heading": 100.0}
#: Default budget: about 10 minutes on one core of the development machine (docs/rl.md).
DEFAULT_STEPS = 150_000


@dataclass
class TrainSettings:
    """Everything one training run depends on (saved in the model's JSON config)."""

    algo: str = "sac"
    mode: str = "residual"
    steps: int = DEFAULT_STEPS
    seed: int = 0
    n_envs: int = 8
    agent_hz: float = 50.0
    budget_xy: float = 0.5
    budget_yaw: float = 0.5
    torque_scale: float = 5.0
    duration: float = 20.0
    base_gains: str = "auto"
    net_arch: tuple[int, ...] = (128, 128)
    init_std: float = 0.1
    warmup: str | None = None
    actor_delay: int | None = None
    reward_scale: float = 100.0
    reward_floor: float = -100.0
    residual_penalty: float = 0.0
    gate: float = 0.0
    reward_weights: dict[str, float] = field(default_factory=lambda: dict(TRAIN_REWARD_WEIGHTS))
    hyperparams: dict[str, Any] = field(default_factory=dict)
    eval_freq: int = 20_000
    eval_episodes: int = 8
    eval_duration: float = 10.0
    checkpoint_freq: int = 50_000
    name: str | None = None
    out: Path = MODELS_DIR
    log_dir: Path | None = Path("runs")
    tensorboard: bool = True
    progress_bar: bool = True
    print_eval: bool = False
    threads: int | None = 1
    device: str = "cpu"
    verbose: int = 0

    def default_name(self) -> str:
        return f"residual_{self.algo}" if self.mode == "residual" else f"{self.algo}_scratch"


def _agent_config(s: TrainSettings):
    from .algos import DEFAULT_HYPERPARAMS
    from .residual import AgentConfig, base_gains

    # direct mode runs only iPDSMC's observer (for the F̂ feature): the paper's, whatever the tuning
    gains, source = base_gains(s.base_gains if s.mode == "residual" else "paper")
    gamma = float({**DEFAULT_HYPERPARAMS[s.algo], **s.hyperparams}.get("gamma", 0.98))
    cfg = AgentConfig(mode=s.mode, agent_hz=s.agent_hz, budget_xy=s.budget_xy, budget_yaw=s.budget_yaw,
                      torque_scale=s.torque_scale, base_gains=gains, reward_scale=s.reward_scale,
                      reward_floor=s.reward_floor, termination_penalty=s.reward_floor / (1.0 - gamma),
                      residual_penalty=s.residual_penalty, gate=s.gate if s.mode == "residual" else 0.0)
    return cfg, source


def train(s: TrainSettings, *, command: str | None = None) -> tuple[Any, dict[str, Any], Path]:
    """Train, evaluate and save one model; returns (model, saved config, model path)."""
    import numpy as np
    import stable_baselines3
    import torch as th
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import VecMonitor

    from baselines.suites import SEED_BASE, TRAIN_OPTIONS

    from .algos import DEFAULT_HYPERPARAMS, make_model
    from .callbacks import TrackingEvalCallback
    from .policy import config_path, default_label
    from .residual import observation_names
    from .vec_env import AgentVecEnv, row_seeds

    if s.threads:
        th.set_num_threads(int(s.threads))
    if s.steps < 1:
        raise ValueError(f"steps must be >= 1, got {s.steps}")
    config, source = _agent_config(s)
    name = s.name or s.default_name()
    env_options = {**TRAIN_OPTIONS, "duration": float(s.duration)}
    venv = AgentVecEnv(s.n_envs, config, env_options, seed=s.seed, reward_weights=s.reward_weights)
    env = VecMonitor(venv)
    run_dir = Path(s.log_dir) / name if s.log_dir is not None else None
    tb = None
    if s.tensorboard and run_dir is not None:
        try:
            import tensorboard  # noqa: F401

            tb = str(run_dir / "tb")
        except ImportError:
            tb = None
    model = make_model(s.algo, env, seed=s.seed, residual=s.mode == "residual", net_arch=s.net_arch,
                       init_std=s.init_std, warmup=s.warmup, actor_delay=s.actor_delay, tensorboard_log=tb, device=s.device,
                       verbose=s.verbose, overrides=s.hyperparams)
    label = default_label(config, s.algo, source)
    callbacks = []
    eval_cb = None
    if s.eval_episodes > 0:
        seeds = [SEED_BASE["train_eval"] + i for i in range(s.eval_episodes)]
        eval_cb = TrackingEvalCallback(config, options=TRAIN_OPTIONS, seeds=seeds, duration=s.eval_duration,
                                       eval_freq=s.eval_freq, label=label,
                                       best_path=None if run_dir is None else run_dir / "best.zip",
                                       log_fn=_printer(s.progress_bar) if s.print_eval else None,
                                       verbose=s.verbose)
        callbacks.append(eval_cb)
    if run_dir is not None and s.checkpoint_freq > 0:
        callbacks.append(CheckpointCallback(max(1, s.checkpoint_freq // s.n_envs), str(run_dir / "checkpoints"),
                                            name_prefix=name))
    t0 = time.perf_counter()
    model.learn(total_timesteps=int(s.steps), callback=CallbackList(callbacks), progress_bar=s.progress_bar,
                tb_log_name=name)
    wall = time.perf_counter() - t0
    eval_time = eval_cb.eval_time if eval_cb else 0.0
    steps_done = int(model.num_timesteps)
    hp = {**DEFAULT_HYPERPARAMS[s.algo], **s.hyperparams}
    meta: dict[str, Any] = {
        "format": "mecanum-train/1",
        "label": label,
        "algo": s.algo,
        "agent": config.to_dict(),
        "base_gains_source": source,
        "observation": observation_names(s.mode),
        "env": {"id": "MecanumTrack-v0", "options": {k: (list(v) if isinstance(v, tuple) else v)
                                                     for k, v in env_options.items()},
                "reward_weights": dict(venv._b.reward_weights),
                "row_seeds": [row_seeds(s.seed, s.n_envs)[0], row_seeds(s.seed, s.n_envs)[-1]]},
        "training": {"steps": steps_done, "seed": s.seed, "n_envs": s.n_envs, "net_arch": list(s.net_arch),
                     "init_std": s.init_std, "actor_delay": int(getattr(model, "actor_delay", 0)), "warmup": s.warmup or ("policy" if s.mode == "residual" else "uniform"),
                     "hyperparams": hp, "command": command},
        "cost": {"wall_s": round(wall, 2), "steps_per_s": round(steps_done / wall, 1),
                 "env_s": round(venv.env_time, 2), "env_share": round(venv.env_time / wall, 3),
                 "eval_s": round(eval_time, 2), "learner_s": round(wall - venv.env_time - eval_time, 2),
                 "simulated_robot_s": round(steps_done * config.period * config.dt, 1),
                 "threads": int(th.get_num_threads()), "machine": platform.processor() or platform.machine()},
        "eval": {"seeds": f"train_eval {SEED_BASE['train_eval']}..+{s.eval_episodes}",
                 "duration_s": s.eval_duration, "history": eval_cb.history if eval_cb else []},
        "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": th.__version__,
                     "numpy": np.__version__, "python": platform.python_version()},
    }
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.zip"
    model.save(str(path))
    config_path(path).write_text(json.dumps(meta, indent=1) + "\n")
    return model, meta, path


def _printer(progress_bar: bool):
    """print() that does not break SB3's progress bar."""
    if progress_bar:
        try:
            from tqdm import tqdm

            return tqdm.write
        except ImportError:
            pass
    return lambda msg: print(msg, flush=True)


def _parser() -> argparse.ArgumentParser:
    d = TrainSettings()
    ap = argparse.ArgumentParser(prog="mecanum-train", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--algo", choices=["sac", "td3", "ppo"], default=d.algo)
    ap.add_argument("--mode", choices=["residual", "direct"], default=d.mode,
                    help="residual on iPDSMC, or plain RL on wheel torques (from scratch)")
    ap.add_argument("--steps", type=int, default=d.steps, help="agent transitions (summed over envs)")
    ap.add_argument("--seed", type=int, default=d.seed, help="seed in [0, 100): torch, numpy and the training rows")
    ap.add_argument("--n-envs", type=int, default=d.n_envs, help="robots simulated as one batch")
    ap.add_argument("--agent-hz", type=float, default=d.agent_hz, help="agent decision rate [Hz] (plant: 1 kHz)")
    ap.add_argument("--budget", type=float, default=d.budget_xy,
                    help="residual budget of the lateral/forward axes [N·m per wheel]")
    ap.add_argument("--budget-yaw", type=float, default=d.budget_yaw, help="residual budget of the yaw axis [N·m]")
    ap.add_argument("--torque-scale", type=float, default=d.torque_scale, help="direct mode: torque of a=±1 [N·m]")
    ap.add_argument("--duration", type=float, default=d.duration, help="training episode length [s]")
    ap.add_argument("--base-gains", default=d.base_gains,
                    help="iPDSMC gains of the base (residual mode): auto (tuned if results/tuned_gains.json has "
                         "them), paper, tuned, or a path; direct mode always uses the paper's observer")
    ap.add_argument("--net-arch", type=int, nargs="+", default=list(d.net_arch), help="hidden layers")
    ap.add_argument("--init-std", type=float, default=d.init_std, help="initial exploration std (residual)")
    ap.add_argument("--warmup", choices=["policy", "uniform"], default=None,
                    help="warm-up actions (default: policy for residual, uniform for direct)")
    ap.add_argument("--actor-delay", type=int, default=None,
                    help="gradient steps before the actor learns (SAC/TD3; default 3000 residual, 0 direct)")
    ap.add_argument("--reward-scale", type=float, default=d.reward_scale)
    ap.add_argument("--reward-floor", type=float, default=d.reward_floor)
    ap.add_argument("--residual-penalty", type=float, default=d.residual_penalty)
    ap.add_argument("--gate", type=float, default=d.gate,
                    help="fade the residual out near the base's sliding surface: scale min(1, |s|/gate) "
                         "[m/s, rad/s] (0: off)")
    ap.add_argument("--heading-weight", type=float, default=d.reward_weights["heading"],
                    help="the env reward's heading weight during training [1/rad²] (env default 10)")
    ap.add_argument("--lr", type=float, default=None, help="learning rate")
    ap.add_argument("--gamma", type=float, default=None)
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--learning-starts", type=int, default=None)
    ap.add_argument("--gradient-steps", type=int, default=None, help="SAC/TD3 updates per batch step of n-envs")
    ap.add_argument("--ent-coef", default=None, help="SAC entropy coefficient (e.g. auto, auto_0.1, 0.01)")
    ap.add_argument("--eval-freq", type=int, default=d.eval_freq, help="steps between evaluations (0: only at the end)")
    ap.add_argument("--eval-episodes", type=int, default=d.eval_episodes, help="held-out episodes (0: no evaluation)")
    ap.add_argument("--eval-duration", type=float, default=d.eval_duration, help="evaluation episode length [s]")
    ap.add_argument("--checkpoint-freq", type=int, default=d.checkpoint_freq, help="steps between checkpoints")
    ap.add_argument("--name", default=None, help="model name (default residual_<algo> / <algo>_scratch)")
    ap.add_argument("--out", type=Path, default=d.out, help="where the final model and its config go")
    ap.add_argument("--log-dir", type=Path, default=d.log_dir, help="checkpoints, best model, TensorBoard")
    ap.add_argument("--no-tensorboard", action="store_true")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--threads", type=int, default=d.threads, help="torch threads (0: torch's default)")
    ap.add_argument("--device", default=d.device)
    ap.add_argument("-v", "--verbose", type=int, default=0)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``mecanum-train``."""
    ap = _parser()
    args = ap.parse_args(argv)
    if not 0 <= args.seed < 100:
        ap.error(f"--seed must be in [0, 100), got {args.seed}")
    hp: dict[str, Any] = {}
    for flag, key in (("lr", "learning_rate"), ("gamma", "gamma"), ("batch_size", "batch_size"),
                      ("learning_starts", "learning_starts"), ("gradient_steps", "gradient_steps")):
        v = getattr(args, flag)
        if v is not None:
            hp[key] = v
    if args.ent_coef is not None:
        hp["ent_coef"] = args.ent_coef if str(args.ent_coef).startswith("auto") else float(args.ent_coef)
    if args.algo == "ppo":
        hp = {k: v for k, v in hp.items() if k not in ("learning_starts", "gradient_steps")}
    s = TrainSettings(algo=args.algo, mode=args.mode, steps=args.steps, seed=args.seed, n_envs=args.n_envs,
                      agent_hz=args.agent_hz, budget_xy=args.budget, budget_yaw=args.budget_yaw,
                      torque_scale=args.torque_scale, duration=args.duration, base_gains=args.base_gains,
                      net_arch=tuple(args.net_arch), init_std=args.init_std, warmup=args.warmup, actor_delay=args.actor_delay,
                      reward_scale=args.reward_scale, reward_floor=args.reward_floor,
                      residual_penalty=args.residual_penalty, gate=args.gate,
                      reward_weights={"heading": args.heading_weight}, hyperparams=hp, eval_freq=args.eval_freq,
                      eval_episodes=args.eval_episodes, eval_duration=args.eval_duration,
                      checkpoint_freq=args.checkpoint_freq, name=args.name, out=args.out, log_dir=args.log_dir,
                      tensorboard=not args.no_tensorboard, progress_bar=not args.no_progress, print_eval=True,
                      threads=args.threads or None, device=args.device, verbose=args.verbose)
    argv_list = list(sys.argv[1:] if argv is None else argv)
    command = "mecanum-train " + " ".join(shlex.quote(a) for a in argv_list)
    try:
        _, meta, path = train(s, command=command.strip())
    except ValueError as exc:
        ap.error(str(exc))
    c = meta["cost"]
    print(f"saved {path} (+ {path.with_suffix('.json').name}); label {meta['label']!r}")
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
