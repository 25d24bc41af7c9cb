"""Gradient tuning of the flexjax closed loop, with derivative-free baselines.

Built on flexjax's public API only. The pieces, one per module:

- :class:`Space` (``_space.py``): the tunables (S_p, S_d, mu, k_s, k_st, dp/dsigma by default)
  and their boxes, including the Lyapunov conditions of (46) and dp/dsigma * T <= 0.5;
  ``z -> Params`` is smooth and bounded for every real z.
- :class:`Objective` (``_objective.py``): J = RMSE + w RMSV on one scenario or a batch (mean,
  smooth max, CVaR), diverged scenarios penalised and counted; its gradient in forward or
  reverse mode; populations evaluated in one batched call.
- :func:`optimize` (``_optimize.py``): Adam (clipped) or L-BFGS, early stopping, atomic
  checkpoints and bitwise resume.
- :func:`search` with :class:`CMAES` or :class:`RandomSearch` (``_baselines.py``): baselines
  at an equal budget.
- :class:`GuidedSearch` (``_guided.py``): random search with a line search along the exact
  gradient in every population; ``use_gradient=False`` is its ablation.
- ``_study.py``: the tuning study's problems and methods (``flexjax tune-study``).
- ``_cost.py``: the measured cost model (simulations per gradient, the cheaper mode),
  ``_scenarios.py``: training and held-out batches, ``_evaluate.py``: reports and the T/2,
  T/4 check, ``_checkpoint.py``: atomic, fingerprinted checkpoints (a corrupt or foreign
  one is refused, naming the file).
"""

from ._baselines import CMAES as CMAES
from ._baselines import RandomSearch as RandomSearch
from ._baselines import SearchResult as SearchResult
from ._baselines import check_budget as check_budget
from ._baselines import search as search
from ._baselines import search_lockstep as search_lockstep
from ._checkpoint import charged_price as charged_price
from ._checkpoint import check_checkpoint as check_checkpoint
from ._checkpoint import load_checkpoint as load_checkpoint
from ._checkpoint import run_fingerprint as run_fingerprint
from ._checkpoint import save_checkpoint as save_checkpoint
from ._cost import GRADIENT_COST as GRADIENT_COST
from ._cost import GRADIENT_MODES as GRADIENT_MODES
from ._cost import choose_mode as choose_mode
from ._cost import gradient_seconds as gradient_seconds
from ._cost import gradient_sims as gradient_sims
from ._cost import measure_cost as measure_cost
from ._cost import value_sims as value_sims
from ._evaluate import PLANT_STEP_TOLERANCE as PLANT_STEP_TOLERANCE
from ._evaluate import evaluate as evaluate
from ._evaluate import friction_regime as friction_regime
from ._evaluate import series_of as series_of
from ._evaluate import step_check as step_check
from ._gradient_cma import GradientCMAES as GradientCMAES
from ._guided import GuidedSearch as GuidedSearch
from ._objective import AGGREGATIONS as AGGREGATIONS
from ._objective import MAX_CHATTER_WEIGHT as MAX_CHATTER_WEIGHT
from ._objective import SMOOTHING as SMOOTHING
from ._objective import Objective as Objective
from ._objective import aggregate as aggregate
from ._objective import exact as exact
from ._objective import smoothed as smoothed
from ._optimize import OPTIMIZERS as OPTIMIZERS
from ._optimize import Settings as Settings
from ._optimize import TuneResult as TuneResult
from ._optimize import optimize as optimize
from ._price import cached_price as cached_price
from ._price import measure_price as measure_price
from ._price import priced as priced
from ._scenarios import HELD_OUT_SEED as HELD_OUT_SEED
from ._scenarios import UNCERTAINTIES as UNCERTAINTIES
from ._scenarios import disjoint as disjoint
from ._scenarios import held_out_batch as held_out_batch
from ._scenarios import robust_ranges as robust_ranges
from ._scenarios import training_batch as training_batch
from ._space import DEFAULT_NAMES as DEFAULT_NAMES
from ._space import EXTRA_NAMES as EXTRA_NAMES
from ._space import MAX_LT as MAX_LT
from ._space import Bound as Bound
from ._space import Space as Space
from ._study import CHATTER_FLAG as CHATTER_FLAG
from ._study import METHODS as METHODS
from ._study import PROBLEMS as PROBLEMS
from ._study import QUASI_NEWTON_MEMORY as QUASI_NEWTON_MEMORY
from ._study import REPORT_CONFIG as REPORT_CONFIG
from ._study import STUDY_METHODS as STUDY_METHODS
from ._study import SWEEP as SWEEP
from ._study import TUNING_CONFIG as TUNING_CONFIG
from ._study import USES_GRADIENT as USES_GRADIENT
from ._study import Problem as Problem
from ._study import priced_problem as priced_problem
from ._study import problem as problem
from ._study import problem_names as problem_names
from ._study import run_method as run_method
from ._study import summarize_problem as summarize_problem
from ._study import table_ii as table_ii
from ._study import with_objective as with_objective
