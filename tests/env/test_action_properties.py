"""Property tests (hypothesis): any action, reset seed or reset options either works or raises a PlacebenchError.

No other exception type escapes ``PlaceRecognitionEnv.step`` / ``reset`` (issue 14, item 12): generated
values cover ints past every dtype, floats, complex numbers, bytes, ragged nesting, numpy arrays of every
dtype and shape, and dicts with known, unknown and non-string keys.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from placebench.env.core import ACTION_KEYS, PlaceRecognitionEnv
from placebench.errors import EnvConfigError, InvalidActionError, PlacebenchError

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

scalars = st.one_of(st.none(), st.booleans(), st.integers(min_value=-2**70, max_value=2**70), st.floats(),
                    st.complex_numbers(), st.text(max_size=3), st.binary(max_size=3))
arrays = hnp.arrays(dtype=st.one_of(hnp.integer_dtypes(), hnp.unsigned_integer_dtypes(), hnp.floating_dtypes(),
                                    hnp.boolean_dtypes(), hnp.complex_number_dtypes()),
                    shape=hnp.array_shapes(min_dims=0, max_dims=2, min_side=0, max_side=3))
anything = st.recursive(st.one_of(scalars, arrays),
                        lambda inner: st.one_of(st.lists(inner, max_size=4), st.tuples(inner, inner),
                                                st.sets(st.integers(), max_size=3),
                                                st.dictionaries(st.text(max_size=2), inner, max_size=2)),
                        max_leaves=6)
# plausible values too, so that generated actions also get past the first check
indices = st.lists(st.integers(min_value=-3, max_value=12), max_size=7)
plausible = st.one_of(st.integers(min_value=-2, max_value=10), st.floats(min_value=-1, max_value=2), indices,
                      hnp.arrays(np.uint64, st.integers(0, 6), elements=st.sampled_from([0, 1, 7, 2**64 - 1])))
values = st.one_of(anything, plausible)
actions = st.one_of(values,
                    st.dictionaries(st.one_of(st.sampled_from(ACTION_KEYS), st.text(max_size=3), st.integers()),
                                    values, max_size=5),
                    st.fixed_dictionaries({"match": values}, optional={k: values for k in ACTION_KEYS[1:]}))
option_values = st.one_of(anything, st.integers(min_value=-2, max_value=40))
options = st.one_of(anything,
                    st.dictionaries(st.one_of(st.sampled_from(["start", "length"]), st.text(max_size=3),
                                              st.integers()), option_values, max_size=3),
                    st.fixed_dictionaries({}, optional={"start": option_values, "length": option_values}))
seeds = st.one_of(st.none(), st.integers(min_value=-2**70, max_value=2**70), scalars)


@pytest.fixture
def env(episode) -> PlaceRecognitionEnv:
    return PlaceRecognitionEnv(episode)


@SETTINGS
@given(action=actions)
def test_any_action_steps_or_raises_a_placebench_error(env: PlaceRecognitionEnv, action: object) -> None:
    env.reset(seed=0)
    try:
        env.step(action)
    except PlacebenchError:
        pass


@SETTINGS
@given(seed=seeds, opts=options)
def test_any_reset_works_or_raises_a_placebench_error(env: PlaceRecognitionEnv, seed: object, opts: object) -> None:
    try:
        env.reset(seed=seed, options=opts)
    except PlacebenchError:
        return
    env.step(-1)  # a reset that worked leaves a usable episode


@pytest.mark.parametrize("action", [
    {"match": 0, "confidence": [None, []]},  # ragged: numpy's ValueError escaped
    {"match": 0, "confidence": ("", b"\x80")},  # undecodable bytes: UnicodeDecodeError escaped
    {"match": 0, "scenes": [None, []]},
    {"match": 0, "ranking": [[1], [1, 2]]},
    {"match": 0, "ranking": np.array([2**64 - 1], dtype=np.uint64)},  # was silently taken as -1 (padding)
])
def test_malformed_action_parts_are_invalid_actions(env: PlaceRecognitionEnv, action: dict) -> None:
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match="action\\["):
        env.step(action)


@pytest.mark.parametrize(("seed", "opts", "match"), [
    (-1, None, "seed must be None or an integer >= 0"),  # gymnasium's own error escaped
    (1.5, None, "seed must be None or an integer >= 0"),
    (True, None, "seed must be None or an integer >= 0"),
    (0, [1, 2], "reset options must be a dict"),  # dict([1, 2]): TypeError escaped
    (0, "ab", "reset options must be a dict"),
    (0, {1: 2, "x": 3}, "unknown reset option"),  # sorting mixed keys: TypeError escaped
])
def test_malformed_reset_arguments_are_env_config_errors(env: PlaceRecognitionEnv, seed: object, opts: object,
                                                         match: str) -> None:
    with pytest.raises(EnvConfigError, match=match):
        env.reset(seed=seed, options=opts)
    env.reset(seed=np.int64(3), options={"start": np.int32(1)})  # numpy integers stay accepted
