"""``mecanum-bench --policy module:attr``: a benchmark row for any Python object with ``predict(obs)``.

``module:attr`` names an importable module (or a ``.py`` file) and an attribute in it (dotted for a
nested one). The attribute is either

- an object with ``predict(obs)`` (SB3's full ``predict(obs, state, episode_start, deterministic)``
  is optional: only the keywords its signature takes are passed), used for every row's batch; or
- a factory (a class or function) returning such an object, called once per batch as
  ``factory(dt=dt)`` when it takes ``dt``, else ``factory()``.

``predict`` gets MecanumTrack-v0's raw observations (N, 19) float32 and returns wheel torques
(N, 4) [N·m] (or ``(torques, state)``, SB3's form); the env clips them to its actuator limit. The
row is labelled by the attribute's name. Everything is checked when the row is made, before any
episode: the import, the attribute, the ``predict`` signature and, for a factory, one call of a fresh
object on a zero observation batch (its result's shape and finiteness).

Importing runs the module's code: that is the user's explicit choice, by name (the trust model of
docs/reliability.md loads nothing executable otherwise).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..registry import PolicyEntry, check_label

__all__ = ["UserPolicy", "user_policy_entry"]

#: SB3's optional ``predict`` keywords.
_KEYWORDS = ("state", "episode_start", "deterministic")
_OBS_DIM, _ACT_DIM = 19, 4


def _import(spec: str) -> tuple[Any, str, str | None]:
    """The object ``module:attr`` names, the attribute's last name (the row's label) and the module's file."""
    module_name, sep, attr = spec.rpartition(":")
    if not sep or not module_name or not attr or not all(part.isidentifier() for part in attr.split(".")):
        raise ValueError(f"--policy must be module:attr (e.g. mypkg.policies:MyPolicy or ./my_policy.py:policy), "
                         f"got {spec!r}")
    try:
        if module_name.endswith(".py"):
            file = Path(module_name)
            if not file.is_file():
                raise ValueError(f"--policy {spec}: file {file} does not exist")
            loader_spec = importlib.util.spec_from_file_location(f"mecanum_user_policy_{file.stem}", file)
            if loader_spec is None or loader_spec.loader is None:
                raise ValueError(f"--policy {spec}: {file} cannot be imported")
            module = importlib.util.module_from_spec(loader_spec)
            sys.modules[loader_spec.name] = module
            loader_spec.loader.exec_module(module)
        else:
            module = importlib.import_module(module_name)
    except ValueError:
        raise
    except ImportError as exc:
        raise ValueError(f"--policy {spec}: cannot import {module_name!r} ({exc}); put its folder on PYTHONPATH or "
                         "name the .py file") from None
    except Exception as exc:  # noqa: BLE001 - the user's module failing at import is one line
        raise ValueError(f"--policy {spec}: importing {module_name!r} raised {type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:200] if str(exc) else ''}") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"--policy {spec}: {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj, attr.split(".")[-1], getattr(module, "__file__", None)


def _predict_keywords(predict: Callable[..., Any], where: str) -> tuple[str, ...]:
    """The SB3 keywords ``predict`` accepts (all for ``**kwargs``); it must take the observation."""
    try:
        sig = inspect.signature(predict)
    except (TypeError, ValueError):
        return ()
    params = list(sig.parameters.values())
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return _KEYWORDS
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    if not positional and not any(p.kind is p.VAR_POSITIONAL for p in params):
        raise ValueError(f"{where}: predict must take the observation batch, its signature is {sig}")
    required = [p.name for p in params[1:] if p.default is p.empty and p.kind is not p.VAR_POSITIONAL
                and p.name not in _KEYWORDS and p.kind is not p.VAR_KEYWORD]
    if required:
        raise ValueError(f"{where}: predict has required parameters {required} beyond the observation")
    return tuple(k for k in _KEYWORDS if k in sig.parameters)


class UserPolicy:
    """A user's object behind SB3's full ``predict``: torques (N, 4) checked for shape and finiteness.

    Args:
        obj: The object with ``predict(obs, ...)``.
        name: Its label, for messages.
    """

    def __init__(self, obj: Any, *, name: str) -> None:
        predict = getattr(obj, "predict", None)
        if not callable(predict):
            raise ValueError(f"--policy {name}: has no predict method (an object with predict(obs), or a factory "
                             "returning one)")
        self.obj = obj
        self.name = name
        self._predict = predict
        self._keywords = _predict_keywords(predict, f"--policy {name}")

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3's ``predict``; only the keywords the object takes are passed on."""
        given = {"state": state, "episode_start": episode_start, "deterministic": deterministic}
        out = self._predict(observation, **{k: given[k] for k in self._keywords})
        action, new_state = (out[0], out[1]) if isinstance(out, tuple) and len(out) == 2 else (out, None)
        obs = np.asarray(observation)
        n = obs.shape[0] if obs.ndim == 2 else 1
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"--policy {self.name}: predict returned {type(action).__name__}, not torques") from None
        want = (n, _ACT_DIM) if obs.ndim == 2 else (_ACT_DIM,)
        if a.shape != want:
            raise ValueError(f"--policy {self.name}: predict returned torques of shape {a.shape} for observations "
                             f"{obs.shape}; expected {want}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"--policy {self.name}: predict returned non-finite torques")
        return a, new_state


def _takes_dt(factory: Callable[..., Any]) -> bool:
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return False
    return "dt" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def user_policy_entry(spec: str) -> PolicyEntry:
    """The benchmark row of ``--policy module:attr`` (module docstring), checked now.

    Raises:
        ValueError: One line naming ``--policy`` and what does not fit.
    """
    obj, name, source = _import(spec)
    label = check_label(name, where=f"--policy {spec}: its name (the row's label)")
    if callable(getattr(obj, "predict", None)) and not inspect.isclass(obj):
        shared = UserPolicy(obj, name=spec)

        def make(dt: float, overrides: Mapping[str, Any]) -> UserPolicy:
            reset = getattr(obj, "reset", None)
            if callable(reset):
                reset()
            return shared
    elif callable(obj):
        def make(dt: float, overrides: Mapping[str, Any]) -> UserPolicy:
            try:
                made = obj(dt=dt) if _takes_dt(obj) else obj()
            except Exception as exc:  # noqa: BLE001 - the user's factory failing is one line
                raise ValueError(f"--policy {spec}: the factory raised {type(exc).__name__}: "
                                 f"{str(exc).splitlines()[0][:200] if str(exc) else ''}") from None
            return UserPolicy(made, name=spec)

        probe = make(1e-3, {})  # a fresh object: the checks of a call, before any episode
        zeros = np.zeros((2, _OBS_DIM), dtype=np.float32)
        try:
            probe.predict(zeros, episode_start=np.ones(2, dtype=bool))
        except ValueError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"--policy {spec}: predict on a zero observation batch (2, {_OBS_DIM}) raised "
                             f"{type(exc).__name__}: {str(exc).splitlines()[0][:200] if str(exc) else ''}") from None
    else:
        raise ValueError(f"--policy {spec}: {type(obj).__name__} is neither an object with predict(obs) nor a "
                         "factory of one")
    info: dict[str, Any] = {"policy": spec}
    if source is not None and Path(source).is_file():  # a resumed benchmark recomputes an edited policy
        from ..io import file_sha256

        info.update(source=str(source), source_sha256=file_sha256(source))
    return PolicyEntry(label, make, {**info, "budget": {"method": f"the user's policy ({spec})",
                                                               "evaluations": "–", "robot_s": None, "wall_s": None}})
