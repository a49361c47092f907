"""Fixtures of the calibration tests: synthetic stand-in models (NOT the engine)."""

from __future__ import annotations

import pytest

from enginecal.calibration import CalibrationModels
from enginecal.calibration.synthetic import (
    synthetic_cov,
    synthetic_models,
    train_standin_networks,
)


@pytest.fixture
def models() -> CalibrationModels:
    """Analytic stand-ins with exact (complex-step) gradients."""
    return synthetic_models()


@pytest.fixture(scope="session")
def mlp_nets():
    """Small MLP stand-ins trained on the analytic function (a few seconds)."""
    return train_standin_networks(n=512, seed=1, structures={"fuel": (6, 6), "map": (6, 6),
                                                             "burn": (6, 6)},
                                  max_epochs=40)


@pytest.fixture
def mlp_models(mlp_nets) -> CalibrationModels:
    return CalibrationModels(fuel=mlp_nets["fuel"], map=mlp_nets["map"], burn=mlp_nets["burn"],
                             cov=synthetic_cov(), displacement_m3=2.4e-3)
