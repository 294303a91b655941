"""``eed reproduce latency``: Wilson intervals and the table of success against latency."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.reproduce import experiments as ex
from eed.reproduce.latency import _cell, by_method, wilson


@given(st.integers(1, 200).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_interval_holds_the_rate_inside_zero_one(kn):
    k, n = kn
    lo, hi = wilson(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_matches_the_closed_form_at_the_ends():
    # k = 0: hi = z^2 / (n + z^2); k = n: lo = n / (n + z^2)
    z2 = 1.96 ** 2
    assert wilson(0, 10)[1] == pytest.approx(z2 / (10 + z2))
    assert wilson(10, 10)[0] == pytest.approx(10 / (10 + z2))
    assert _cell((0, 0)) == "-" and _cell((8, 10)).startswith("8/10 = 80 % [")


def test_rates_are_grouped_by_method_and_latency():
    rates = {f"{m}-d{d:g}": {120.0: (1, 2, ["eval"])} for m, _, _ in ex.LATENCY_METHODS[:2] for d in (0.0, 15.0)}
    table = by_method(rates, [120.0])
    assert set(table) == {"nopmpc", "predictor"} and table["nopmpc"][15.0] == {120.0: (1, 2)}
    names = {v.name for v in ex.LATENCY.variants}
    assert len(names) == len(ex.LATENCY_METHODS) * len(ex.LATENCIES_MS)


def test_every_registered_latency_method_builds_a_valid_config_and_control_source():
    """A method registered before its sweep must name options that exist (a typo or a missing
    option would fail only when its sweep starts)."""
    from eed.learning.config import LearnConfig
    from eed.options import controls

    for v in ex.LATENCY.variants:
        cfg = LearnConfig(**v.overrides)
        assert controls(cfg) is not None, v.name
