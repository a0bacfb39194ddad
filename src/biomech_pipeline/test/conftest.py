"""Shared fixtures: the default models are generated once per test session."""

import pytest

from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import ModelOptions


@pytest.fixture(scope="session")
def right_model():
    return BiomechModel.default(ModelOptions(side="right"))


@pytest.fixture(scope="session")
def left_model():
    return BiomechModel.default(ModelOptions(side="left"))
