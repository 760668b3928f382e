"""State of a batch of robots and its step: the engine behind both environments.

:class:`RobotBatch` owns the per-robot arrays (state, time, packed scenario rows, buffers) and calls
the compiled :func:`mecanum_env.core.batch_step`. :class:`~mecanum_env.env.MecanumTrackEnv` is a
batch of one; :class:`~mecanum_env.vector_env.MecanumTrackVectorEnv` a batch of N.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from typing import Any

import numpy as np

from .core import N_TRIG, N_WEIGHTS, batch_step, batch_step_exact, slots, workspace
from .disturbances import IMPULSE_TIME, N_DIST, STEP_TIME
from .observation import OBS_DIM
from .params import N_PARAMS, RobotParams
from .references import N_REF, REFERENCES
from .scenarios import FIELDS, Scenario, ScenarioConfig, make_config, sample_scenario
from .validation import check_mapping, show

__all__ = ["RobotBatch", "DEFAULT_REWARD_WEIGHTS", "episode_config", "check_initial_state"]

#: Reward weights: position [1/m²], heading [1/rad²], effort and smoothness (of torques divided by
#: the action bound); see the environment's docstring.
DEFAULT_REWARD_WEIGHTS: dict[str, float] = {"position": 100.0, "heading": 10.0, "effort": 0.01, "smoothness": 1.0}

_OPTION_KEYS = frozenset(FIELDS) | {"preset", "initial_state"}
#: Robots per window within which the step's order groups robots by kind (16 blocks).
_SORT_WINDOW = 1024


def episode_config(preset: str | ScenarioConfig, overrides: Mapping[str, Any],
                   options: Mapping[str, Any] | None) -> tuple[ScenarioConfig, np.ndarray | None]:
    """The config of one episode: ``preset`` + constructor ``overrides`` + ``reset(options=...)``.

    Checks everything (a pure function: nothing is drawn or changed), so that a reset that gets
    past it cannot fail.

    Returns:
        The config and the initial state given in the options, shape (6,), or None.

    Raises:
        ValueError: Options not a mapping, an unknown key, or any value out of its range.
    """
    opts = check_mapping("options", options, "a dict of reset options")
    unknown = set(opts) - _OPTION_KEYS
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: {sorted(_OPTION_KEYS)}")
    preset = opts.pop("preset", preset)
    init = opts.pop("initial_state", None)
    if "params" in opts and isinstance(opts["params"], Mapping):
        base = overrides.get("params", RobotParams())
        base = base if isinstance(base, RobotParams) else RobotParams().replace(**base)
        opts["params"] = base.replace(**opts["params"])
    cfg = make_config(preset, **{**overrides, **opts})
    if init is not None:
        init = check_initial_state(init)
    return cfg, init


#: Largest |x|, |y| [m] and |φ| [rad], and largest |velocity| [m/s, rad/s] of an ``initial_state``.
INITIAL_POSE_BOUND, INITIAL_VELOCITY_BOUND = 1e3, 100.0


def check_initial_state(value: Any) -> np.ndarray:
    """An ``initial_state`` option as the state (x, y, φ, ẋ, ẏ, φ̇), shape (6,); 3 values are a pose at rest."""
    msg = (f"initial_state must be 3 (pose) or 6 (pose and velocity) finite real numbers, |x|, |y|, |φ| <= "
           f"{INITIAL_POSE_BOUND:g} m/rad and |velocity| <= {INITIAL_VELOCITY_BOUND:g} m/s or rad/s, "
           f"got {show(value)}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(msg) from None
    if arr.dtype.kind not in "iuf" or arr.shape not in ((3,), (6,)):
        raise ValueError(msg)
    init = np.zeros(6)
    init[:arr.shape[0]] = arr
    bound = np.array([INITIAL_POSE_BOUND] * 3 + [INITIAL_VELOCITY_BOUND] * 3)
    if not np.all(np.abs(init) <= bound):  # also False for NaN
        raise ValueError(msg)
    return init


class RobotBatch:
    """Arrays of N robots and the step that advances them.

    Args:
        n: Number of robots.
        dt: Control period [s].
        substeps: RK4 steps per control period.
        action_bound: The action space's bound [N·m]; also the torque scale of the effort terms.
        reward_weights: Overrides of :data:`DEFAULT_REWARD_WEIGHTS`.
        max_position_error: Divergence bound on the position error [m].
        max_heading_error: Divergence bound on the wrapped heading error [rad].
    """

    def __init__(self, n: int, *, dt: float, substeps: int, action_bound: float,
                 reward_weights: Mapping[str, float] | None, max_position_error: float,
                 max_heading_error: float) -> None:
        weights = dict(DEFAULT_REWARD_WEIGHTS)
        for key, val in dict(reward_weights or {}).items():
            if key not in weights:
                raise ValueError(f"unknown reward weight {key!r}; valid: {list(weights)}")
            if not (math.isfinite(float(val)) and float(val) >= 0):
                raise ValueError(f"reward weight {key!r} must be a finite number >= 0, got {val}")
            weights[key] = float(val)
        for name, v in (("max_position_error", max_position_error), ("max_heading_error", max_heading_error)):
            if not (v > 0):
                raise ValueError(f"{name} must be > 0, got {v}")
        self.reward_weights = weights
        self.n = n
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.w = np.array([weights["position"], weights["heading"], weights["effort"], weights["smoothness"],
                           action_bound, max_position_error, max_heading_error], dtype=np.float64)
        assert self.w.shape == (N_WEIGHTS,)
        self.state = np.zeros((n, 6))
        self.t = np.zeros(n)
        self.k = np.zeros(n, dtype=np.int64)
        self.n_steps = np.ones(n, dtype=np.int64)
        self.plant = np.tile(RobotParams().to_array(), (n, 1))
        self.ref = np.zeros((n, N_REF))
        self.dist = np.zeros((n, N_DIST))
        self.nstd = np.zeros((n, 6))
        self.key = np.zeros(n, dtype=np.uint64)
        self.tau_prev = np.zeros((n, 4))
        self.obs = np.zeros((n, OBS_DIM), dtype=np.float32)
        self.terms = np.zeros((n, 3))
        self.reward = np.zeros(n)
        self.err = np.zeros((n, 3))
        self.qdd = np.zeros((n, 3))
        self.tau_dist = np.zeros((n, 4))
        self.diverged = np.zeros(n, dtype=bool)
        # φ, cos φ, sin φ, t, τ_d at the end of the last step (a cache, see batch_step)
        self.trig = np.full((n, N_TRIG), np.nan)
        self.active = np.ones(n, dtype=bool)
        # the robots in the order batch_step takes them, sorted by kind (see _kind) so that its blocks
        # of robots share the terms they use
        self.order = np.arange(n, dtype=np.int64)
        self.kind = np.zeros(n, dtype=np.int64)
        self.exact = np.zeros(n, dtype=bool)  # robots batch_step left to batch_step_exact
        self._reset = np.zeros(n, dtype=bool)  # the robots reset_rows observes
        self._work = workspace()  # the step's scratch, so that it allocates nothing
        # each block's constants, kept from step to step (see core.slots); gen counts each robot's
        # episodes, so that a slot filled before a robot's reset is never used for its new episode
        self.gen = np.zeros(n, dtype=np.int64)
        self._slots = slots(n)
        self.action = np.zeros((n, 4))
        self.ref_names: list[str] = [""] * n
        self._row0: tuple[np.ndarray, ...] | None = None  # see single_outcome
        assert self.plant.shape[1] == N_PARAMS

    def __getstate__(self) -> dict[str, Any]:
        # a copy makes its own views of robot 0's rows (copied, they would be arrays of their own)
        return {**self.__dict__, "_row0": None}

    _OUTPUTS = ("obs", "terms", "reward", "err", "qdd", "tau_dist", "diverged")
    _outputs = operator.attrgetter(*_OUTPUTS)

    def renew_outputs(self, *, keep: bool) -> tuple[np.ndarray, ...]:
        """Give the per-step output arrays (obs, terms, reward, err, qdd, tau_dist, diverged) new storage.

        The vector env hands these arrays to its caller and renews them before the batch writes
        again, so that an array it returned is never modified. ``keep`` copies the contents (for a
        partial reset); without it the new arrays are uninitialised, for a step that writes every row.
        Returns the previous arrays (for :meth:`restore_outputs`).
        """
        old = self._outputs(self)
        # one update of the instance's attributes, without a Python loop (this runs every step of
        # the vector env)
        self.__dict__.update(zip(self._OUTPUTS, map(np.copy if keep else np.empty_like, old)))
        self._row0 = None
        return old

    def restore_outputs(self, arrays: tuple[np.ndarray, ...]) -> None:
        """Put back the arrays :meth:`renew_outputs` returned (after a step that raised)."""
        self.__dict__.update(zip(self._OUTPUTS, arrays))
        self._row0 = None

    def load(self, i: int, sc: Scenario, state0: np.ndarray | None = None) -> None:
        """Start robot ``i`` on scenario ``sc`` at t = 0 (``state0`` overrides the scenario's)."""
        self.state[i] = sc.state0 if state0 is None else state0
        self.t[i] = 0.0
        self.k[i] = 0
        self.n_steps[i] = max(1, int(round(sc.duration / self.dt)))
        self.plant[i] = sc.plant
        self.ref[i] = sc.reference
        self.dist[i] = sc.disturbance
        self.gen[i] += 1  # its constant rows changed (see core.slots)
        self.trig[i] = np.nan  # its cached τ_d is that of another disturbance
        self.nstd[i] = sc.noise_std
        self.key[i] = sc.noise_key
        self.tau_prev[i] = 0.0
        self.terms[i] = 0.0
        self.reward[i] = 0.0
        self.diverged[i] = False
        self.ref_names[i] = sc.reference_name
        self.kind[i] = self._kind(sc)
        self.err[i] = 0.0
        self.qdd[i] = 0.0
        self.tau_dist[i] = 0.0

    @staticmethod
    def _kind(sc: Scenario) -> int:
        """Which terms the step evaluates for this scenario: its reference, sinusoidal disturbance,
        disturbance events, noise (robots of one kind share them in a block of the step).

        The reference is the most significant part: sorted by kind, robots of one reference are
        contiguous, so that the fewest blocks mix references (the random one's sums of sinusoids
        are the dearest term that differs between robots of a preset)."""
        d = sc.disturbance
        events = math.isfinite(d[STEP_TIME]) or math.isfinite(d[IMPULSE_TIME])
        return (bool(d[:8].any()) + 2 * events + 4 * bool(sc.noise_std.any())
                + 8 * REFERENCES.index(sc.reference_name))

    def reset_rows(self, idx: np.ndarray, cfg: ScenarioConfig, rngs: list[np.random.Generator],
                   state0: np.ndarray | None = None) -> None:
        """Draw and load a new scenario for each robot in ``idx``, each from its own generator, and
        write their observations; regroups the step's order where a robot's kind changed."""
        kinds = self.kind.copy()
        for i in idx:
            self.load(int(i), sample_scenario(cfg, rngs[int(i)]), state0)
        if not np.array_equal(kinds, self.kind):
            # by kind within windows of _SORT_WINDOW robots: blocks of one kind, whose robots stay
            # near each other in memory
            self.order = np.lexsort((self.kind, np.arange(self.n) // _SORT_WINDOW))
        self._reset[idx] = True
        try:
            batch_step(self.action, self._reset, self.order, *self._args(), self.exact, self.gen, *self._slots,
                       *self._work, True)
        finally:
            self._reset[idx] = False

    def _args(self) -> tuple:
        """The arrays and settings of :func:`~mecanum_env.core.batch_step` between ``order`` and ``exact``."""
        return (self.state, self.t, self.k, self.plant, self.ref, self.dist, self.nstd, self.key, self.tau_prev,
                self.dt, self.substeps, self.w, self.obs, self.terms, self.err, self.qdd, self.tau_dist,
                self.diverged, self.reward, self.trig)

    def step(self, action: np.ndarray, active: np.ndarray) -> None:
        """Advance the robots flagged in ``active`` under ``action`` (N, 4) [N·m], float64 C-contiguous.

        Writes ``terms`` (r_tracking, r_effort, r_smoothness) and their sum ``reward``, equal bit for bit
        to ``terms.sum(axis=1)``.
        """
        args = self._args()
        bad, flagged = batch_step(action, active, self.order, *args, self.exact, self.gen, *self._slots, *self._work,
                                  False)
        if bad >= 0:
            raise ValueError(f"action must be finite wheel torques [N·m]; robot {bad} got {action[bad].tolist()}")
        if flagged:
            batch_step_exact(action, self.exact, self.order, *args, *self._work)

    def single_outcome(self) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Robot 0's last step as a single env returns it: (obs, reward, terminated, truncated, info).

        The one definition of a single env's ``step`` result and ``info`` keys (the eq. 13 and the
        MuJoCo env both return it); every array is a copy.
        """
        # Python scalars by item()/tolist() and robot 0's rows as views made once (until the arrays are
        # renewed): this runs every step of a single env
        rows = self._row0
        if rows is None:
            rows = self._row0 = (self.obs[0], self.state[0], self.qdd[0], self.tau_prev[0], self.tau_dist[0],
                                 self.err[0], self.terms[0])
        obs, state, qdd, tau_prev, tau_dist, err, terms = rows
        r_tracking, r_effort, r_smoothness = terms.tolist()
        terminated = self.diverged.item(0)
        truncated = self.k.item(0) >= self.n_steps.item(0)
        info = {"t": self.t.item(0), "state": state.copy(), "qdd": qdd.copy(), "tau_applied": tau_prev.copy(),
                "tau_disturbance": tau_dist.copy(), "error": err.copy(), "r_tracking": r_tracking,
                "r_effort": r_effort, "r_smoothness": r_smoothness}
        return obs.copy(), r_tracking + r_effort + r_smoothness, terminated, truncated, info
