import warnings

import pytest


@pytest.fixture(autouse=True)
def _quiet_optimizer_warnings():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=RuntimeWarning, module="botorch")
        warnings.filterwarnings("ignore", message=".*requires_grad.*")
        yield
