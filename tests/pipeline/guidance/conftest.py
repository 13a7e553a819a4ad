import warnings

import pytest

from tests.pipeline.guidance.tiny_t2v import build_tiny_t2v


@pytest.fixture(scope="session")
def tiny_t2v_dir(tmp_path_factory):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_tiny_t2v(tmp_path_factory.mktemp("t2v"))
