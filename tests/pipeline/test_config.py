"""The options model refuses what it would otherwise silently misread."""

from __future__ import annotations

import pytest

from pipeline.config import AnimateOptions, LossWeights
from pipeline.errors import ErrorCode, InputError


def test_a_schedule_key_that_names_no_loss_is_refused_naming_the_valid_ones():
    with pytest.raises(InputError) as caught:
        AnimateOptions.parse({"optimize": {"schedule": {"smoth": [0.5, 1.0]}}})
    error = caught.value
    assert error.code is ErrorCode.invalid_options
    assert error.field == "options.optimize.schedule"
    assert "unknown loss 'smoth'" in error.message
    assert all(name in error.message for name in LossWeights.model_fields)


def test_a_schedule_of_real_losses_is_kept():
    options = AnimateOptions.parse({"optimize": {"schedule": {"smooth": [0.5, 1.0], "mosds": [1, 0]}}})
    assert options.optimize.schedule == {"smooth": (0.5, 1.0), "mosds": (1.0, 0.0)}
    assert set(AnimateOptions().optimize.schedule) <= set(LossWeights.model_fields)  # the defaults
