"""Neural-network surrogates (dissertation §3.3–3.5, docs/design.md §6.4).

* :class:`MLPSurrogate` — tanh–tanh–linear MLP, Levenberg–Marquardt on msereg (3-2),
  restarts, optional early stopping, analytic input gradients, validity domain; an
  :class:`enginecal.estimator.Estimator` (``fit(table)``, ``predict``, ``predict_gradient``,
  ``in_domain``, ``save`` / ``load``).
* :func:`structure_search` — the systematic procedure of Fig. 3-6.
* :func:`committee_network` — the mean of networks trained on one table, as one network.
* :class:`CascadeEnsemble` — state networks feeding a committee of networks (the burn-duration
  inverse network: MAP and residual fraction first).
* :func:`save_model` / :func:`load_model` (JSON or NPZ, never pickle) and
  :func:`export_onnx`.
"""

from enginecal.surrogate.cascade import CascadeEnsemble
from enginecal.surrogate.domain import ValidityDomain
from enginecal.surrogate.mlp import MLPSurrogate, TrainingRecord, committee_network
from enginecal.surrogate.search import (
    ErrorCriterion,
    SearchResult,
    error_metrics,
    split_indices,
    structure_search,
)
from enginecal.surrogate.store import export_onnx, load_model, model_from_dict, save_model

__all__ = [
    "CascadeEnsemble",
    "ErrorCriterion",
    "MLPSurrogate",
    "SearchResult",
    "TrainingRecord",
    "ValidityDomain",
    "committee_network",
    "error_metrics",
    "export_onnx",
    "load_model",
    "model_from_dict",
    "save_model",
    "split_indices",
    "structure_search",
]
