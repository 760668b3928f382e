"""One training run: :class:`TrainSettings` → a trained, evaluated, saved model (``mecanum-train``'s work).

:func:`train` builds the batched training env (:class:`train.vec_env.AgentVecEnv`) on the randomised
training distribution (:data:`baselines.suites.TRAIN_OPTIONS`, training seeds), the SB3 model
(:func:`train.algos.make_model`), the held-out evaluation (:class:`train.callbacks.TrackingEvalCallback`)
and writes ``<out>/<name>.zip`` and its JSON sidecar ``<out>/<name>.json`` atomically; the sidecar
records the zip's SHA-256 (which :func:`train.policy.load_policy` checks before it reads the weights),
the network structure the loader rebuilds the actor from (:func:`train.actor.network_record`), the
agent config, the evaluation curve, the cost and the provenance (:func:`baselines.io.provenance`).
Library code: it sets no global state (the CLI sets torch's thread count).
"""

from __future__ import annotations

import io
import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["DEFAULT_OUT", "DEFAULT_STEPS", "TRAIN_REWARD_WEIGHTS", "TrainSettings", "agent_config", "save_model",
           "train", "write_model"]

#: Where a run writes by default: git-ignored, never the shipped models (train/models is written only
#: by the documented reproduction commands, which name ``--out train/models``).
DEFAULT_OUT = Path("runs") / "train"
#: The env's reward weights during training: the heading weight raised from 10 to 100 1/rad², so that
#: 1 mrad costs what 1 mm costs (with the env's default the agent traded heading for position).
TRAIN_REWARD_WEIGHTS: dict[str, float] = {"heading": 100.0}
#: Default budget (docs/rl.md: the cost table).
DEFAULT_STEPS = 150_000


@dataclass
class TrainSettings:
    """Everything one training run depends on (saved in the model's JSON config).

    Attributes:
        out: Folder of the final ``<name>.zip`` + ``<name>.json``.
        log_dir: Folder of ``<name>/best.zip`` and ``<name>/checkpoints/`` (None: none).
        (The other fields are the ``mecanum-train`` flags of the same name; ``--help`` describes them.)
    """

    algo: str = "sac"
    mode: str = "residual"
    base: str = "ipdsmc"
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
    log_weight: float = 0.0
    vanishing: bool = False
    gate: float = 0.0
    gate_mode: str = "fade"
    boost_range: float = 1.0
    boost_floor: float = 0.0
    reward_weights: dict[str, float] = field(default_factory=lambda: dict(TRAIN_REWARD_WEIGHTS))
    hyperparams: dict[str, Any] = field(default_factory=dict)
    eval_freq: int = 20_000
    eval_episodes: int = 16
    eval_duration: float = 10.0
    checkpoint_freq: int = 50_000
    name: str | None = None
    out: Path = DEFAULT_OUT
    log_dir: Path | None = DEFAULT_OUT
    tensorboard: bool = True
    progress_bar: bool = True
    print_eval: bool = False
    device: str = "cpu"
    verbose: int = 0

    def default_name(self) -> str:
        return f"residual_{self.algo}" if self.mode == "residual" else f"{self.algo}_scratch"


def agent_config(s: TrainSettings) -> tuple[Any, str]:
    """The :class:`~train.residual.AgentConfig` of a run and where its base gains came from."""
    from .algo_table import algo_spec
    from .config import AgentConfig, base_gains

    # direct mode runs only iPDSMC's observer (for the F̂ feature): the paper's, whatever the tuning
    base = s.base if s.mode == "residual" else "ipdsmc"
    gains, source = base_gains(s.base_gains if s.mode == "residual" else "paper", base)
    gamma = float({**algo_spec(s.algo).hyperparams, **s.hyperparams}.get("gamma", 0.98))
    if not 0.0 < gamma < 1.0:
        raise ValueError(f"gamma must be in (0, 1), got {gamma}")
    cfg = AgentConfig(mode=s.mode, base=base, agent_hz=s.agent_hz, budget_xy=s.budget_xy, budget_yaw=s.budget_yaw,
                      torque_scale=s.torque_scale, base_gains=gains, reward_scale=s.reward_scale,
                      reward_floor=s.reward_floor, termination_penalty=s.reward_floor / (1.0 - gamma),
                      residual_penalty=s.residual_penalty, log_weight=s.log_weight,
                      gate=s.gate if s.mode == "residual" else 0.0,
                      gate_mode=s.gate_mode if s.mode == "residual" else "fade", boost_range=s.boost_range,
                      boost_floor=s.boost_floor)
    return cfg, source


def save_model(model: Any, meta: dict[str, Any], out: Path, name: str) -> Path:
    """Write ``<out>/<name>.zip`` (SB3's ``save``) and its sidecar ``<out>/<name>.json``, atomically."""
    buf = io.BytesIO()
    model.save(buf)
    return write_model(buf.getvalue(), meta, out, name)


def write_model(data: bytes, meta: dict[str, Any], out: Path, name: str) -> Path:
    """Write the zip bytes ``data`` as ``<out>/<name>.zip`` and ``meta`` plus their SHA-256 as the sidecar.

    The zip is written first and the sidecar last, so a reader never finds a sidecar whose hash
    names a zip that is not there yet.
    """
    import hashlib

    from baselines.io import atomic_write_bytes, atomic_write_json

    from .policy import config_path

    path = Path(out) / f"{name}.zip"
    atomic_write_bytes(path, data)
    atomic_write_json(config_path(path), {**meta, "sha256": hashlib.sha256(data).hexdigest()})
    return path


def _tensorboard_dir(s: TrainSettings, run_dir: Path | None) -> str | None:
    """Where SB3 writes TensorBoard logs (None: no run folder, or tensorboard not installed)."""
    if not s.tensorboard or run_dir is None:
        return None
    from mecanum_env.optional import try_import

    with try_import("tensorboard", extra="rl") as tb_import:
        import tensorboard  # noqa: F401
    return str(run_dir / "tb") if tb_import.is_successful() else None


def _callbacks(s: TrainSettings, config: Any, label: str, run_dir: Path | None, name: str) -> tuple[list[Any], Any]:
    """The held-out evaluation (or None) and checkpoint callbacks of a run: (callbacks, evaluation callback)."""
    from stable_baselines3.common.callbacks import CheckpointCallback

    from baselines.suites import SEED_BASE, TRAIN_OPTIONS

    from .callbacks import TrackingEvalCallback

    callbacks: list[Any] = []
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
    return callbacks, eval_cb


def _run_metadata(s: TrainSettings, *, model: Any, venv: Any, config: Any, source: str, label: str,
                  env_options: dict[str, Any], eval_cb: Any, prov: dict[str, Any], wall: float,
                  cpu: float) -> dict[str, Any]:
    """The model's JSON sidecar: agent, env, training settings, cost, evaluation history, provenance."""
    import numpy as np
    import stable_baselines3
    import torch as th

    from baselines.suites import SEED_BASE

    from .actor import network_record
    from .algo_table import algo_spec
    from .features import observation_names
    from .vec_env import row_seeds

    eval_time = eval_cb.eval_time if eval_cb else 0.0
    steps_done = int(model.num_timesteps)
    hp = {**algo_spec(s.algo).hyperparams, **s.hyperparams}
    return {
        "format": "mecanum-train/1",
        "label": label,
        "algo": s.algo,
        "agent": config.to_dict(),
        "base_gains_source": source,
        "observation": observation_names(s.mode),
        "network": network_record(model),
        "env": {"id": "MecanumTrack-v0", "options": {k: (list(v) if isinstance(v, tuple) else v)
                                                     for k, v in env_options.items()},
                "reward_weights": dict(venv.reward_weights),
                "row_seeds": [row_seeds(s.seed, s.n_envs)[0], row_seeds(s.seed, s.n_envs)[-1]]},
        "training": {"steps": steps_done, "seed": s.seed, "n_envs": s.n_envs, "net_arch": list(s.net_arch),
                     "init_std": s.init_std, "actor_delay": int(getattr(model, "actor_delay", 0)),
                     "vanishing": s.vanishing,
                     "warmup": s.warmup or ("policy" if s.mode == "residual" else "uniform"),
                     "hyperparams": hp, "command": prov["command"]},
        "cost": {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "steps_per_s": round(steps_done / wall, 1),
                 "updates": int(getattr(model, "_n_updates", 0)),
                 "env_s": round(venv.env_time, 2), "env_share": round(venv.env_time / wall, 3),
                 "eval_s": round(eval_time, 2), "learner_s": round(wall - venv.env_time - eval_time, 2),
                 "simulated_robot_s": round(steps_done * config.period * config.dt, 1),
                 "threads": int(th.get_num_threads()), "machine": platform.processor() or platform.machine()},
        "eval": {"seeds": f"train_eval {SEED_BASE['train_eval']}..+{s.eval_episodes}",
                 "duration_s": s.eval_duration, "history": eval_cb.history if eval_cb else []},
        "provenance": prov,
        "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": th.__version__,
                     "numpy": np.__version__, "python": platform.python_version()},
    }


def train(s: TrainSettings, *, command: str | None = None) -> tuple[Any, dict[str, Any], Path]:
    """Train, evaluate and save one model; returns (model, saved config, model path).

    Raises:
        ValueError: One line for a setting out of range (before any training).
    """
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecMonitor

    from baselines.io import check_writable_dir, mask_secrets, provenance
    from baselines.suites import TRAIN_OPTIONS

    from .algos import make_model
    from .policy import default_label, read_model_config
    from .vec_env import AgentVecEnv

    if s.steps < 1:
        raise ValueError(f"steps must be >= 1, got {s.steps}")
    if not (math.isfinite(s.duration) and s.duration > 0):
        raise ValueError(f"duration must be a finite number > 0 [s], got {s.duration}")
    config, source = agent_config(s)
    name = s.name or s.default_name()
    check_writable_dir(s.out, name="out")
    env_options = {**TRAIN_OPTIONS, "duration": float(s.duration)}
    venv = AgentVecEnv(s.n_envs, config, env_options, seed=s.seed, reward_weights=s.reward_weights)
    env = VecMonitor(venv)
    run_dir = Path(s.log_dir) / name if s.log_dir is not None else None
    model = make_model(s.algo, env, seed=s.seed, residual=s.mode == "residual", net_arch=s.net_arch,
                       init_std=s.init_std, warmup=s.warmup, actor_delay=s.actor_delay, vanishing=s.vanishing,
                       tensorboard_log=_tensorboard_dir(s, run_dir), device=s.device, verbose=s.verbose,
                       overrides=s.hyperparams)
    label = default_label(config, s.algo, source)
    callbacks, eval_cb = _callbacks(s, config, label, run_dir, name)
    prov = provenance()  # of the code as it starts, not as it is when the run ends
    if command is not None:
        prov["command"] = mask_secrets(command)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=int(s.steps), callback=CallbackList(callbacks), progress_bar=s.progress_bar,
                tb_log_name=name)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    meta = _run_metadata(s, model=model, venv=venv, config=config, source=source, label=label,
                         env_options=env_options, eval_cb=eval_cb, prov=prov, wall=wall, cpu=cpu)
    path = save_model(model, meta, Path(s.out), name)
    return model, read_model_config(path), path
def _printer(progress_bar: bool):
    """print() that does not break SB3's progress bar."""
    if progress_bar:
        from mecanum_env.optional import try_import

        with try_import("tqdm", extra="rl") as tq:
            from tqdm import tqdm
        if tq.is_successful():
            return tqdm.write
    return lambda msg: print(msg, flush=True)
