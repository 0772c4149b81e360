"""Fixtures the generator tests share."""

import pytest


@pytest.fixture(scope="module")
def backbone():
    """The scoring backbone the generators frame their views for: a tiny random Zero123 (256-px images)."""
    from gen2sm.backbones.zero123 import Zero123Backbone

    return Zero123Backbone.random()
