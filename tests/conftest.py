"""Fixtures shared by the controller tests."""

import pytest

from dip_swingup.catalog import reference_trajectory
from dip_env.robustness import load_scenario


@pytest.fixture(scope="session")
def nominal():
    """The ``nominal`` scenario (validated dictionary)."""
    return load_scenario("nominal")


@pytest.fixture(scope="session")
def optimal(nominal):
    """The optimal swing-up for the nominal scenario's t_f (cached by the catalog)."""
    return reference_trajectory("optimal", nominal["tf"])
