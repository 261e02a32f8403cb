import pytest

from mosaic_drake.plants.acrobot import acrobot_modules


@pytest.fixture(scope="session")
def paper_modules():
    """The paper's four modules at R = 0.002."""
    return acrobot_modules(0.002)

