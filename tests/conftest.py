"""Fixtures shared by the controller tests."""

import pytest

from dip_env.bench import load_scenario, validate_scenario
from dip_swingup.catalog import reference_trajectory


@pytest.fixture(scope="session")
def nominal():
    """The ``nominal`` scenario (validated dictionary) tracking the paper's reference, the
    ``optimal`` fixture, on which the controller tests were written."""
    return validate_scenario({**load_scenario("nominal"), "winding": "paper"})


@pytest.fixture(scope="session")
def optimal(nominal):
    """The optimal swing-up for the nominal scenario's t_f (cached by the catalog)."""
    return reference_trajectory("optimal", nominal["tf"])
