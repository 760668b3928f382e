"""Trained agents as policies on the raw MecanumTrack-v0 observation: what the benchmark loads.

:func:`load_policy` reads a model saved by ``mecanum-train`` (``<name>.zip`` plus its config
``<name>.json``) and returns an :class:`AgentPolicy`: the deterministic actor on the env's observation
batch (N, 19) → wheel torques (N, 4). Inside, it runs exactly what the training wrapper runs
(:class:`train.residual.AgentCore`): iPDSMC on every call (1 kHz) and the agent every ``period``
calls, on the agent observation of :func:`train.residual.agent_observation`, the action held in
between.

Trust model: nothing executable is read from a model file. An SB3 ``.zip`` holds pickles (its
``data`` entry), and unpickling runs code; the loader never opens ``data``. It reads the sidecar
JSON (format, algorithm, network structure, :class:`~train.residual.AgentConfig`) and the zip's
``policy.pth`` through ``torch.load(weights_only=True)``, and rebuilds the actor in float64
(:mod:`train.actor`), bit-identical across machines. A model is opened only when its benchmark row
is built (:meth:`PolicyEntry.make <baselines.registry.PolicyEntry>`), and only after the SHA-256 of
the ``.zip`` matches the one its sidecar records (``mecanum-train`` writes it); a mismatch, a missing
hash or a truncated file is refused with a one-line ``ValueError``. SB3's own ``load`` (which
unpickles) is for files you made, such as your own training runs.

The benchmark finds these policies without importing ``train``: :func:`shipped_policies` and
:func:`model_entry` are registered in ``pyproject.toml`` under the entry-point groups of
:mod:`baselines.registry`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


from .config import AgentConfig
from .core import AgentCore

__all__ = ["FORMAT", "AgentPolicy", "agent_config_of", "benchmark_label", "checked_call", "config_path",
           "default_label", "load_policy", "model_budget", "model_entry", "read_model_config", "shipped_models", "shipped_policies"]

#: The format tag of the JSON sidecar ``mecanum-train`` writes.
FORMAT = "mecanum-train/1"



def __getattr__(name: str) -> Any:
    # ALGOS: the algorithms of train.algo_table, read on each access
    if name == "ALGOS":
        from .algo_table import algo_names

        return algo_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def default_label(config: AgentConfig, algo: str, gains_source: str = "paper") -> str:
    """The benchmark label of a model: "iPDSMC + residual SAC", "iPDSMC (tuned) + tuned constant + residual
    PPO" (on the boosted base) or "SAC (from scratch)"."""
    name = algo.upper()
    if config.mode == "direct":
        return f"{name} (from scratch)"
    base = "iPDSMC" if gains_source == "paper" else "iPDSMC (tuned)"
    if config.base == "ipdsmc_boost":
        base = "iPDSMC (tuned) + tuned constant" if gains_source != "paper" else "iPDSMC + boost"
    return f"{base} + residual {name}"


def config_path(model_path: str | Path) -> Path:
    """``<name>.json`` next to ``<name>.zip``."""
    p = Path(model_path)
    return p.with_name(p.name[:-4] + ".json") if p.name.endswith(".zip") else p.with_suffix(".json")


class AgentPolicy:
    """A trained agent (residual on iPDSMC, or plain) behind an actor's ``predict``, batched over N robots.

    Args:
        model: The actor: a :class:`train.actor.Actor` as :func:`load_policy` rebuilds it, or a live SB3
            model during training (anything with ``predict(obs, deterministic=...)`` on agent observations).
        config: Its :class:`~train.residual.AgentConfig`.
        label: Benchmark label.
        meta: The saved config (for reports).
        base_overrides: Gains of the base controller that replace the config's, e.g. a scenario's
            ω0 = 50 rad/s as per-robot rows (N, 3) (:class:`~train.residual.AgentCore`).

    Attributes:
        controller: iPDSMC (its ``components`` hold F̂ for the benchmark's observer metrics).
        residual_rms: RMS of the agent actions taken so far (a ∈ [-1, 1]; a diagnostic).
    """

    def __init__(self, model: Any, config: AgentConfig, *, label: str, meta: Mapping[str, Any] | None = None,
                 base_overrides: Mapping[str, Any] | None = None) -> None:
        self.model = model
        self.config = config
        self.label = label
        self.meta = dict(meta or {})
        self.core = AgentCore(config, base_overrides=base_overrides)
        self.controller = self.core.controller
        self._n: int | None = None
        self._phase = np.zeros(0, dtype=np.int64)
        self._held = np.zeros((0, config.action_dim))
        self._sq = 0.0
        self._count = 0

    @property
    def dt(self) -> float:
        return self.config.dt

    @property
    def residual_rms(self) -> float:
        return float(np.sqrt(self._sq / self._count)) if self._count else 0.0

    def reset(self, batch_size: int | None = None) -> None:
        """Forget everything; the next call (or ``batch_size``) fixes the batch size."""
        self._n = None
        if batch_size is not None:
            self._allocate(int(batch_size))

    def _allocate(self, n: int) -> None:
        self._n = n
        self.core.reset(n)
        self._phase = np.zeros(n, dtype=np.int64)
        self._held = np.zeros((n, self.config.action_dim))

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Wheel torques (N, 4) float32 [N·m] for raw MecanumTrack-v0 observations (N, 19) (or (19,))."""
        # checked before any state changes: a rejected call allocates nothing and resets no row
        batch, single, mask = checked_call(observation, episode_start, self._n)
        n = batch.shape[0]
        if self._n is None:
            self._allocate(n)
        if mask is not None:
            if mask.any():
                self.core.reset_rows(mask)
                self._phase[mask] = 0
                self._held[mask] = 0.0
        core = self.core
        tau_base = core.base(batch)
        due = self._phase % self.config.period == 0
        if due.any():
            agent_obs = core.observe(batch, tau_base)[due]
            act, _ = self.model.predict(agent_obs, deterministic=deterministic)
            act = np.clip(np.asarray(act, dtype=np.float64).reshape(agent_obs.shape[0], -1), -1.0, 1.0)
            self._held[due] = act
            core.last_action[due] = act
            core.decide(due)
            self._sq += float(np.sum(act * act)) / act.shape[1]
            self._count += act.shape[0]
        self._phase += 1
        tau = core.command(tau_base, self._held)
        return (tau[0] if single else tau), None

    def __repr__(self) -> str:
        return f"AgentPolicy({self.label!r}, mode={self.config.mode!r}, agent_hz={self.config.agent_hz})"


def checked_call(observation: Any, episode_start: Any, fixed: int | None
                 ) -> tuple[np.ndarray, bool, np.ndarray | None]:
    """A held policy's ``predict`` arguments, checked before any state changes.

    Returns:
        The observation batch (N, 19), whether one observation (19,) was given, and the episode-start
        mask (N,) or None.

    Raises:
        ValueError: A bad observation or mask, or N other than the batch size ``fixed`` (None: any).
    """
    from baselines.policies import check_episode_start, check_observation

    batch, single = check_observation(observation)
    n = batch.shape[0]
    if fixed is not None and n != fixed:
        raise ValueError(f"the batch size is fixed at {fixed}, got {n} observations (call reset())")
    mask = None if episode_start is None else check_episode_start(episode_start, n)
    return batch, single, mask


def read_model_config(path: str | Path) -> dict[str, Any]:
    """The JSON sidecar of model ``path`` (``<name>.json``), checked for its format; reads no zip.

    Raises:
        ValueError: One line if the sidecar is missing, not JSON or not a ``mecanum-train`` config.
    """
    from baselines.io import read_json

    cfg_file = config_path(path)
    if not cfg_file.is_file():
        if str(path).endswith(".zip") and not Path(path).exists():
            raise ValueError(f"model file {path} does not exist")
        raise ValueError(f"model config {cfg_file} does not exist (mecanum-train writes it next to the .zip)")
    meta = read_json(cfg_file, what="model config")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        fmt = meta.get("format") if isinstance(meta, dict) else None
        raise ValueError(f"{cfg_file} is not a mecanum-train config (format {fmt!r}, expected {FORMAT!r})")
    return meta


def _verify(path: Path, meta: Mapping[str, Any]) -> None:
    from baselines.io import file_sha256

    want = meta.get("sha256")
    if not isinstance(want, str):
        raise ValueError(f"model config {config_path(path)} records no sha256 of {path.name}; refusing to read it")
    got = file_sha256(path)
    if got != want:
        raise ValueError(f"model file {path} does not match the sha256 recorded in {config_path(path).name} "
                         f"({got[:12]}… != {want[:12]}…); refusing to read it")


def load_policy(path: str | Path, dt: float = 1e-3, *, base_overrides: Mapping[str, Any] | None = None) -> AgentPolicy:
    """Load a model saved by ``mecanum-train`` as a benchmark policy, reading only weights and JSON.

    The zip's ``policy.pth`` is read (weights-only) after its SHA-256 matches the one recorded in its
    JSON sidecar, and the actor is rebuilt from the sidecar (module docstring: trust model).

    Args:
        path: ``<name>.zip``; its config ``<name>.json`` must sit next to it.
        dt: The env's control period [s]; the agent keeps its decision rate (``agent_hz``), so
            ``1/(agent_hz·dt)`` must be an integer.
        base_overrides: Gains of the base controller to replace (residual mode), e.g. the
            benchmark's per-robot ω0 rows of the paper's ω0 = 50 rad/s scenarios.

    Raises:
        ValueError: One line for missing files, a hash mismatch, a config this version cannot read,
            or weights that are damaged or do not fit the config.
    """
    from .actor import network_spec, read_actor

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file {path} does not exist")
    meta = read_model_config(path)
    config = agent_config_of(meta, config_path(path))
    spec = network_spec(meta, where=str(config_path(path)))
    _verify(path, meta)
    if abs(dt - config.dt) > 1e-15:
        config = config.replace(dt=float(dt))
    actor = read_actor(path, spec, obs_dim=config.obs_dim, action_dim=config.action_dim)
    label = _label(meta, config, config_path(path))
    return AgentPolicy(actor, config, label=label, meta=meta, base_overrides=base_overrides)


def _label(meta: Mapping[str, Any], config: AgentConfig, where: Path) -> str:
    """The sidecar's ``label`` (checked: one printable line) or the default one."""
    from baselines.registry import check_label

    label = meta.get("label")
    if label is None or label == "":
        return default_label(config, str(meta.get("algo")), meta.get("base_gains_source", "paper"))
    return check_label(label, where=f"{where}: key 'label'")


def agent_config_of(meta: Mapping[str, Any], where: str | Path) -> AgentConfig:
    """The :class:`~train.residual.AgentConfig` of a sidecar's ``agent`` entry, every field as recorded.

    Raises:
        ValueError: One line naming ``where`` and the key ``agent``.
    """
    agent = meta.get("agent")
    if not isinstance(agent, Mapping):
        raise ValueError(f"{where}: key 'agent' must be an object of AgentConfig fields, got {type(agent).__name__}")
    try:
        return AgentConfig.from_dict(agent)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: key 'agent': {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None


def model_entry(path: str | Path, *, vecnormalize: str | Path | None = None) -> Any:
    """The benchmark row (:class:`baselines.registry.PolicyEntry`) of a model file, or None.

    The ``mecanum_track.model_loaders`` entry point. A ``.zip`` with a ``mecanum-train`` sidecar: reads
    only the sidecar; the zip is verified and its weights read when the row's ``make(dt, overrides)``
    is called, with the scenario's gain overrides (ω0 = 50 rad/s) passed to the model's base
    controller. A plain SB3 zip (no sidecar): :func:`train.sb3_zip.plain_entry`, with
    ``vecnormalize`` (SB3's ``VecNormalize`` statistics) if given.

    Returns:
        None for a file that is neither.

    Raises:
        ValueError: One line naming the file: a plain zip that cannot be benchmarked, or
            ``vecnormalize`` given for a ``mecanum-train`` model.
    """
    from baselines.registry import PolicyEntry

    path = Path(path)
    if path.suffix != ".zip":
        return None
    meta = None
    if config_path(path).is_file():
        try:
            meta = read_model_config(path)
        except ValueError:
            meta = None
    if meta is None:
        from .sb3_zip import is_sb3_zip, plain_entry

        return plain_entry(path, vecnormalize=vecnormalize) if is_sb3_zip(path) else None
    if vecnormalize is not None:
        raise ValueError(f"--vecnormalize is for plain SB3 zips; {path} is a mecanum-train model (its sidecar "
                         f"{config_path(path).name} says how it reads observations)")
    config = agent_config_of(meta, config_path(path))
    label = _label(meta, config, config_path(path))
    gains = dict(config.base_gains) if config.mode == "residual" else {}

    def make(dt: float, overrides: Mapping[str, Any]) -> AgentPolicy:
        known = {k: v for k, v in dict(overrides).items() if k in gains}
        return load_policy(path, dt=dt, base_overrides=known or None)

    return PolicyEntry(label, make, {"model": str(path), "gains": gains, "sha256": meta.get("sha256"),
                                     "budget": model_budget(meta)})


def model_budget(meta: Mapping[str, Any]) -> dict[str, Any] | None:
    """What a model cost to obtain, from its sidecar (the benchmark's budget table), or None if unrecorded.

    ``evaluations`` names the agent steps and robots; a residual on a tuned base says so (the base's own
    tuning is its row's budget)."""
    cost, training = meta.get("cost"), meta.get("training")
    if not isinstance(cost, Mapping) or not isinstance(training, Mapping):
        return None
    agent = meta.get("agent", {})
    algo = str(meta.get("algo", "?")).upper()
    if agent.get("mode") == "direct":
        how = f"{algo} from scratch"
    else:
        base = "the tuned constant" if agent.get("base") == "ipdsmc_boost" else "iPDSMC"
        how = f"{algo} residual on {base}" + (" (plus that row's tuning)" if meta.get("base_gains_source") != "paper" else "")
    steps, robots = training.get("steps"), training.get("n_envs")
    evaluations = f"{int(steps):,} agent steps, {robots} robots" if steps else "–"
    if meta.get("algo") == "es" and training.get("iterations"):
        es = training.get("es", {})
        evaluations = (f"{int(training['iterations'])} iterations × {robots} episodes of {es.get('duration', '?')} s "
                       f"({int(steps):,} agent steps)")
    return {"method": how, "evaluations": evaluations,
            "robot_s": cost.get("simulated_robot_s"), "wall_s": cost.get("wall_s")}


def shipped_models() -> list[Path]:
    """The shipped models (package data ``train/models/*.zip`` that have a JSON sidecar), sorted."""
    from importlib import resources

    root = Path(str(resources.files("train") / "models"))
    return sorted(p for p in root.glob("*.zip") if config_path(p).is_file()) if root.is_dir() else []


def benchmark_label(path: str | Path) -> str:
    """The row label ``mecanum-bench --model path`` gives a saved model, as
    :func:`baselines.benchmark.policies.default_policies` (the benchmark's own rule) gives it: its own
    label, or ``"<label> (<file stem>)"`` beside a discovered model of that label with other bytes."""
    from baselines.benchmark.policies import default_policies
    from baselines.registry import entry_for_file

    discovered = {e.label for e in default_policies(tuned_file=None, discover=True)}
    added = [e.label for e in default_policies(tuned_file=None, models=[path], discover=True)
             if e.label not in discovered]
    # nothing added: the file is a discovered row's model (the same bytes), that row
    return added[0] if added else entry_for_file(path).label


def shipped_policies() -> list[Any]:
    """The benchmark rows of the shipped models (the ``mecanum_track.policies`` entry point).

    Cheap: reads the JSON sidecars only; no zip is opened until a row's ``make`` is called.
    """
    entries = []
    for p in shipped_models():
        entry = model_entry(p)
        if entry is not None:
            entries.append(entry)
    return entries
