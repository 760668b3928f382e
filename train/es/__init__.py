"""Evolution strategies for the residual on the tuned constant (``python -m train.es``, docs/rl.md).

:func:`run_es` searches the weights of the residual's actor over whole episodes on the tuner's cost J
(:mod:`train.es.search`); :class:`PopulationActor` runs one actor per robot of a batch
(:mod:`train.es.population`). The result is a model file like ``mecanum-train``'s (an SB3 PPO zip with
its JSON sidecar, ``algo: "es"``), so the benchmark and :func:`train.policy.load_policy` read it as any other.
"""

from .population import ActorLayout, PopulationActor
from .search import DEFAULT_OUT, FAIL_COST, STATE_FILE, ESSettings, evaluate_heldout, run_es

__all__ = ["DEFAULT_OUT", "FAIL_COST", "STATE_FILE", "ActorLayout", "ESSettings", "PopulationActor",
           "evaluate_heldout", "run_es"]
