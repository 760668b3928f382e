"""Evolution strategies on the residual's actor: search its weights over whole episodes, on the cost J.

One iteration draws K directions ε_k in weight space and runs the actor θ + σε_k and θ − σε_k on the
same training episode (one fresh episode of the training distribution per direction, 2K robots in one
batch), scores each episode with the tuner's cost J (:func:`baselines.cost.episode_cost`), and moves θ
along Σ_k (J⁻_k − J⁺_k)/std · ε_k with Adam (antithetic, variance-normalised steps: Salimans et al. 2017,
Mania et al. 2018). Pairs on the same episode cancel the variance between episodes, which dwarfs what the
residual changes; the step is credited to a whole episode, so nothing has to assign credit across the
0.5 s transient where a state-dependent boost pays (docs/rl.md).

The actor is PPO's (tanh MLP, zero output layer), so θ = 0 in the output commands the base row bit for bit.
Every ``eval_every`` iterations θ is scored on the held-out ``train_eval`` episodes and the best one by
mean J is kept (the tuner's held-out selection); the saved model is that one. The run's state (θ, Adam's
moments, the generator, the history) is written atomically after every iteration into the run folder,
and the same settings resume exactly from it.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .population import ActorLayout, PopulationActor

__all__ = ["DEFAULT_OUT", "ESSettings", "FAIL_COST", "STATE_FILE", "evaluate_heldout", "run_es"]

#: Where a run writes by default (git-ignored): the model, and the run folder ``<log_dir>/<name>``.
DEFAULT_OUT = Path("runs") / "train"
#: The run folder's state file (resume).
STATE_FILE = "es_state.npz"
#: J given to an episode that fails (diverges or leaves the arena): well above any tracking episode's.
FAIL_COST = 100.0
_ADAM = (0.9, 0.999, 1e-8)


@dataclass(frozen=True)
class ESSettings:
    """One evolution-strategies run (``python -m train.es``; ``--help`` names each field's flag).

    Attributes:
        base_gains: Gains of the boosted base: ``"tuned"``, ``"paper"`` or a tuned-gains file.
        boost_range: The residual's factor on the fixed boost is max(boost_floor, 1 + boost_range·a).
        boost_floor: The lowest factor, in [0, 1] (1: the residual only adds to the tuned constant).
        agent_hz: Agent decisions per second [Hz] (1000/agent_hz an integer).
        duration: Training episode length [s].
        iterations: ES iterations.
        directions: Directions K per iteration (2K robots per batch).
        sigma: Exploration step σ in weight space.
        lr: Adam's step size.
        net_arch: Hidden units of the tanh actor.
        seed: Seeds the initial weights, the directions and the training episodes (0..99).
        eval_every: Iterations between held-out evaluations (the last iteration is always evaluated).
        eval_episodes: Held-out ``train_eval`` episodes.
        eval_duration: Held-out episode length [s].
        name: Model file name (no folder).
        out: Folder of ``<name>.zip`` + ``<name>.json``.
        log_dir: Parent of the run folder ``<log_dir>/<name>`` (the state that resumes a run).
    """

    base_gains: str = "tuned"
    boost_range: float = 3.0
    boost_floor: float = 1.0
    agent_hz: float = 10.0
    duration: float = 10.0
    iterations: int = 150
    directions: int = 64
    sigma: float = 0.05
    lr: float = 0.02
    net_arch: tuple[int, ...] = (16, 16)
    seed: int = 0
    eval_every: int = 10
    eval_episodes: int = 16
    eval_duration: float = 10.0
    name: str = "residual_es"
    out: Path = DEFAULT_OUT
    log_dir: Path = DEFAULT_OUT

    def __post_init__(self) -> None:
        def check(key: str, low: float, high: float, *, integer: bool = False, low_open: bool = False) -> None:
            v = getattr(self, key)
            ok = isinstance(v, (int, np.integer)) and not isinstance(v, bool) if integer else (
                isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v))
            if not ok or not ((low < v) if low_open else (low <= v)) or not v <= high:
                kind = "an integer" if integer else "a number"
                raise ValueError(f"{key} must be {kind} in {'(' if low_open else '['}{low:g}, {high:g}], got {v!r}")

        check("boost_range", 0.0, 100.0, low_open=True)
        check("boost_floor", 0.0, 1.0)
        check("agent_hz", 0.0, 1000.0, low_open=True)
        check("duration", 0.0, 60.0, low_open=True)
        check("iterations", 1, 100_000, integer=True)
        check("directions", 1, 500, integer=True)
        check("sigma", 0.0, 1.0, low_open=True)
        check("lr", 0.0, 1.0, low_open=True)
        check("seed", 0, 99, integer=True)
        check("eval_every", 1, 100_000, integer=True)
        check("eval_episodes", 1, 256, integer=True)
        check("eval_duration", 0.0, 60.0, low_open=True)
        if not (isinstance(self.net_arch, tuple) and 1 <= len(self.net_arch) <= 4
                and all(isinstance(u, int) and not isinstance(u, bool) and 1 <= u <= 256 for u in self.net_arch)):
            raise ValueError(f"net_arch must be 1 to 4 integers in [1, 256], got {self.net_arch!r}")
        if not self.name or "/" in self.name or "\\" in self.name or self.name.startswith(".") or len(self.name) > 100:
            raise ValueError(f"name must be a plain file name of at most 100 characters, got {self.name!r}")

    def signature(self) -> dict[str, Any]:
        """What the run's trajectory depends on: not its folders and name, nor ``iterations`` (a run
        resumed with more iterations continues the same search)."""
        d = asdict(self)
        for key in ("name", "out", "log_dir", "iterations"):
            d.pop(key)
        d["net_arch"] = list(self.net_arch)
        return d


def _config(s: ESSettings) -> tuple[Any, str]:
    from ..residual import AgentConfig, base_gains

    gains, source = base_gains(s.base_gains, "ipdsmc_boost")
    return AgentConfig(base="ipdsmc_boost", gate_mode="boost", base_gains=gains, boost_range=s.boost_range,
                       boost_floor=s.boost_floor, agent_hz=s.agent_hz), source


def _episode_cost(policy: Any, *, seeds: list[int], duration: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """J (failures at :data:`FAIL_COST`) and the metrics of ``policy`` on one training episode per seed."""
    from baselines.cost import episode_cost
    from baselines.suites import TRAIN_OPTIONS

    from ..callbacks import evaluate_tracking

    m = evaluate_tracking(policy, options=TRAIN_OPTIONS, seeds=seeds, duration=duration)
    j = episode_cost(m["rmse_pos"], m["rmse_phi"], m["chattering"])
    bad = ~np.isfinite(j) | np.asarray(m["failed"], dtype=bool)
    return np.where(bad, FAIL_COST, j), m


def evaluate_heldout(policy: Any, s: ESSettings) -> dict[str, np.ndarray]:
    """J and the metrics of ``policy`` (a benchmark adapter) on the run's held-out episodes."""
    from baselines.suites import SEED_BASE

    seeds = [SEED_BASE["train_eval"] + i for i in range(s.eval_episodes)]
    j, m = _episode_cost(policy, seeds=seeds, duration=s.eval_duration)
    return {"J": j, **m}


def _template(s: ESSettings, config: Any) -> Any:
    """The untrained PPO model whose actor layout θ uses (its seeded initial hidden weights are θ's start)."""
    from baselines.suites import TRAIN_OPTIONS

    from ..algos import make_model
    from ..vec_env import AgentVecEnv

    venv = AgentVecEnv(1, config, {**TRAIN_OPTIONS, "duration": float(s.duration)}, seed=s.seed)
    return make_model("ppo", venv, seed=s.seed, residual=True, net_arch=s.net_arch, init_std=0.1,
                      tensorboard_log=None, device="cpu", verbose=0)


def _as_saved(theta: np.ndarray) -> np.ndarray:
    """θ as the saved model holds it (SB3 keeps float32 weights): what every held-out score is of."""
    return theta.astype(np.float32).astype(np.float64)


def _theta_of(model: Any, layout: ActorLayout) -> np.ndarray:
    state = model.policy.state_dict()
    return layout.flatten([(state[w].double().numpy(), state[b].double().numpy()) for w, b in layout.state_keys])


def _set_theta(model: Any, layout: ActorLayout, theta: np.ndarray) -> None:
    import torch as th

    state = model.policy.state_dict()
    for (wk, bk), (w, b) in zip(layout.state_keys, layout.split(theta), strict=True):
        state[wk] = th.as_tensor(np.ascontiguousarray(w), dtype=state[wk].dtype)
        state[bk] = th.as_tensor(np.ascontiguousarray(b), dtype=state[bk].dtype)
    model.policy.load_state_dict(state)


def _signature_digest(s: ESSettings, config: Any) -> str:
    from baselines.benchmark.resume import code_version

    desc = json.dumps({"settings": s.signature(), "agent": config.to_dict(), "code": code_version(["train"])},
                      sort_keys=True, default=str)
    return hashlib.sha256(desc.encode()).hexdigest()[:20]


def _save_state(path: Path, st: dict[str, Any]) -> None:
    import io

    from baselines.io import atomic_write_bytes

    buf = io.BytesIO()
    meta = {k: v for k, v in st.items() if not isinstance(v, np.ndarray)}
    np.savez(buf, **{k: v for k, v in st.items() if isinstance(v, np.ndarray)},
             meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
    atomic_write_bytes(path, buf.getvalue())


def _load_state(path: Path, digest: str) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            st = {k: z[k] for k in z.files if k != "meta"}
            meta = json.loads(bytes(z["meta"]).decode())
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"run state {path} is damaged ({type(exc).__name__}); delete it to start over") from None
    if meta.get("digest") != digest:
        raise ValueError(f"run state {path} belongs to a run with other settings or code; use another --name "
                         f"or delete it to start over")
    return {**meta, **st}


def run_es(s: ESSettings, *, command: str | None = None,
           progress: Callable[[int, int, dict[str, float] | None], None] | None = None,
           on_resume: Callable[[Path, int], None] | None = None) -> tuple[Path, dict[str, Any]]:
    """Run (or resume) an ES search and save the best held-out actor as ``<out>/<name>.zip`` + sidecar.

    Args:
        s: The run's settings.
        command: The command line to record in the provenance (secrets masked).
        progress: Called after every iteration with (iteration, iterations, the held-out row if one was
            just evaluated).
        on_resume: Called with (the run folder, the iteration it resumes after) when a saved run state
            was found and accepted, before any iteration.

    Returns:
        (model path, its sidecar).

    Raises:
        ValueError: One line for bad settings or a run folder holding another run (before any work).
    """
    import torch as th

    from baselines.io import check_writable_dir, mask_secrets, provenance
    from baselines.suites import SEED_BASE

    from ..policy import AgentPolicy, default_label, read_model_config
    from ..run import save_model

    config, source = _config(s)
    check_writable_dir(s.out, name="out")
    run_dir = check_writable_dir(Path(s.log_dir) / s.name, name="log_dir")
    state_path = run_dir / STATE_FILE
    digest = _signature_digest(s, config)
    st = _load_state(state_path, digest)
    if st is not None and on_resume is not None:
        on_resume(run_dir, int(st["iteration"]))
    layout = ActorLayout(config.obs_dim, s.net_arch, config.action_dim)
    label = default_label(config, "es", source)
    model = _template(s, config)
    prov = provenance()
    if command is not None:
        prov["command"] = mask_secrets(command)
    if st is None:
        t0, c0 = time.perf_counter(), time.process_time()
        theta = _theta_of(model, layout)
        base = evaluate_heldout(AgentPolicy(layout.actor(theta), config, label=label), s)
        st = {"digest": digest, "iteration": 0, "history": [],
              "rng": np.random.default_rng([s.seed, 7]).bit_generator.state,
              "base_J": base["J"].tolist(), "base_rmse": base["rmse_pos"].tolist(), "best_J": float(np.mean(base["J"])),
              "best_iteration": 0, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
              "episodes": 0,
              "theta": theta, "best_theta": theta.copy(), "m": np.zeros_like(theta), "v": np.zeros_like(theta)}
        st["history"].append(_row(st, 0, base, s, config, policy_rms=0.0))
        _save_state(state_path, st)
    rng = np.random.default_rng()
    rng.bit_generator.state = st["rng"]
    theta, m, v = st["theta"], st["m"], st["v"]
    b1, b2, eps_adam = _ADAM
    k = s.directions
    while st["iteration"] < s.iterations:
        t0, c0 = time.perf_counter(), time.process_time()
        it = st["iteration"] + 1
        eps = rng.standard_normal((k, layout.n_params))
        seeds = rng.integers(SEED_BASE["train"], SEED_BASE["train_eval"], size=k).tolist()
        pop = PopulationActor(layout, np.concatenate([theta + s.sigma * eps, theta - s.sigma * eps]))
        j, _ = _episode_cost(AgentPolicy(pop, config, label=label), seeds=seeds * 2, duration=s.duration)
        d = j[:k] - j[k:]
        g = (d / (d.std() + 1e-12)) @ eps / k if d.std() > 0 else np.zeros_like(theta)
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        theta = theta - s.lr * (m / (1 - b1 ** it)) / (np.sqrt(v / (1 - b2 ** it)) + eps_adam)
        row = None
        st.update(iteration=it, theta=theta, m=m, v=v, rng=rng.bit_generator.state, episodes=st["episodes"] + 2 * k)
        if it % s.eval_every == 0 or it == s.iterations:
            saved = _as_saved(theta)
            policy = AgentPolicy(layout.actor(saved), config, label=label)
            held = evaluate_heldout(policy, s)
            row = _row(st, it, held, s, config, policy_rms=policy.residual_rms, train_J=float(np.mean(j)))
            st["history"].append(row)
            if row["J"] < st["best_J"]:
                st.update(best_J=row["J"], best_iteration=it, best_theta=saved)
        st["wall_s"] += time.perf_counter() - t0
        st["cpu_s"] += time.process_time() - c0
        _save_state(state_path, st)
        if progress is not None:
            progress(it, s.iterations, row)
    _set_theta(model, layout, st["best_theta"])
    meta = _metadata(s, st, config=config, source=source, label=label, prov=prov, threads=int(th.get_num_threads()))
    path = save_model(model, meta, Path(s.out), s.name)
    return path, read_model_config(path)


def _row(st: dict[str, Any], it: int, held: dict[str, np.ndarray], s: ESSettings, config: Any, *,
         policy_rms: float, train_J: float | None = None) -> dict[str, Any]:
    """One evaluation row, with the keys of :class:`train.callbacks.TrackingEvalCallback`'s plus J."""
    base_rmse, base_j = np.asarray(st["base_rmse"]), np.asarray(st["base_J"])
    rp = held["rmse_pos"]
    row = {"timesteps": int(st["episodes"] * round(s.duration * config.agent_hz)), "iteration": it,
           "rmse_pos_mm": float(np.nanmean(rp) * 1e3), "rmse_phi_mrad": float(np.nanmean(held["rmse_phi"]) * 1e3),
           "max_pos_mm": float(np.nanmean(held["max_pos"]) * 1e3), "fail_rate": float(np.mean(held["failed"])),
           "residual_rms": float(policy_rms), "d_rmse_pos_vs_ipdsmc_mm": float(np.nanmean(rp - base_rmse) * 1e3),
           "ipdsmc_rmse_pos_mm": float(np.nanmean(base_rmse) * 1e3), "J": float(np.mean(held["J"])),
           "d_J": float(np.mean(held["J"] - base_j))}
    if train_J is not None:
        row["train_J"] = train_J
    return row


def _metadata(s: ESSettings, st: dict[str, Any], *, config: Any, source: str, label: str, prov: dict[str, Any],
              threads: int) -> dict[str, Any]:
    """The model's JSON sidecar (the keys ``mecanum-train`` writes, with the ES settings as ``training``)."""
    import stable_baselines3

    from baselines.suites import SEED_BASE, TRAIN_OPTIONS

    from ..residual import observation_names

    steps = int(st["episodes"] * round(s.duration * config.agent_hz))
    eval_robot_s = len(st["history"]) * s.eval_episodes * s.eval_duration
    return {
        "format": "mecanum-train/1",
        "label": label,
        "algo": "es",
        "agent": config.to_dict(),
        "base_gains_source": source,
        "observation": observation_names("residual"),
        "network": {"activation": "tanh", "net_arch": list(s.net_arch), "zero_features": None},
        "env": {"id": "MecanumTrack-v0", "options": {k: (list(v) if isinstance(v, tuple) else v)
                                                     for k, v in {**TRAIN_OPTIONS, "duration": s.duration}.items()},
                "episode_seeds": f"drawn from train {SEED_BASE['train']}..{SEED_BASE['train_eval'] - 1}"},
        "training": {"steps": steps, "seed": s.seed, "n_envs": 2 * s.directions, "net_arch": list(s.net_arch),
                     "iterations": int(st["iteration"]), "episodes": int(st["episodes"]),
                     "best_iteration": int(st["best_iteration"]), "es": s.signature(), "command": prov["command"]},
        "cost": {"wall_s": round(float(st["wall_s"]), 2), "cpu_s": round(float(st["cpu_s"]), 2),
                 "steps_per_s": round(steps / max(float(st["wall_s"]), 1e-9), 1),
                 "simulated_robot_s": round(st["episodes"] * s.duration + eval_robot_s, 1),
                 "threads": threads, "machine": platform.processor() or platform.machine()},
        "eval": {"seeds": f"train_eval {SEED_BASE['train_eval']}..+{s.eval_episodes}",
                 "duration_s": s.eval_duration, "selection": "lowest mean held-out J", "history": st["history"]},
        "provenance": prov,
        "versions": {"stable_baselines3": stable_baselines3.__version__, "numpy": np.__version__,
                     "python": platform.python_version()},
    }
