import os

import pytest


def pytest_addoption(parser):
    parser.addoption("--update-goldens", action="store_true", help="rewrite tests/golden/ from the current output")


@pytest.fixture
def update_goldens(request) -> bool:
    return request.config.getoption("--update-goldens")


@pytest.fixture(scope="session", autouse=True)
def _private_decoder_cache(tmp_path_factory):
    """Tests never write into the user's ~/.cache: one decoder cache per test session."""
    old = os.environ.get("NSPEC_CACHE_DIR")
    os.environ["NSPEC_CACHE_DIR"] = str(tmp_path_factory.mktemp("decoder-cache"))
    yield
    if old is None:
        os.environ.pop("NSPEC_CACHE_DIR", None)
    else:
        os.environ["NSPEC_CACHE_DIR"] = old
