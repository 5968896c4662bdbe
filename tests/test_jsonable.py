"""The one JSON encoder for numpy/JAX values, and the sweep's JSON and CSV files."""

import csv
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ladjax import policy
from ladjax.data import jsonable


@given(
    hnp.arrays(
        st.sampled_from([np.float64, np.float32, np.int32, np.int64, np.bool_]),
        hnp.array_shapes(min_dims=0, max_dims=3, max_side=4),
    )
)
def test_arrays_round_trip_exactly(a):
    text = jsonable.dumps({"a": a, "j": jnp.asarray(a), "s": a[()] if a.ndim == 0 else a[0]})
    back = json.loads(text)
    np.testing.assert_array_equal(np.asarray(back["a"], a.dtype), a)
    np.testing.assert_array_equal(np.asarray(back["j"], a.dtype), np.asarray(jnp.asarray(a)))
    # NaN != NaN: compare as arrays, where equal NaNs count as equal
    np.testing.assert_array_equal(np.asarray(json.loads(jsonable.dumps(a.tolist())), a.dtype), a)


def test_scalars_sets_and_errors():
    assert json.loads(jsonable.dumps([np.float32(0.5), np.int64(3), np.bool_(True)])) == [
        0.5,
        3,
        True,
    ]
    assert type(jsonable.json_default(np.int64(3))) is int
    assert jsonable.dumps({"s": {3, 1, 2}, "f": frozenset({"b", "a"})}) == (
        '{"s": [1, 2, 3], "f": ["a", "b"]}'
    )
    with pytest.raises(TypeError, match="object is not JSON-serialisable"):
        jsonable.dumps({"x": object()})


def test_to_jsonable_nonfinite():
    value = {1: np.array([1.0, np.nan]), "t": (np.inf, None, "x")}
    assert jsonable.to_jsonable(value, nonfinite="null") == {
        "1": [1.0, None],
        "t": [None, None, "x"],
    }
    kept = jsonable.to_jsonable(value)
    assert math.isnan(kept["1"][1]) and kept["t"][0] == math.inf
    json.dumps(jsonable.to_jsonable(value, nonfinite="null"), allow_nan=False)  # strict JSON
    with pytest.raises(ValueError, match="nonfinite"):
        jsonable.to_jsonable(1.0, nonfinite="nan")


def _result():
    return policy.SweepResult(
        values={"w_h": np.array([0.5, 0.6])},
        metrics={
            "auc_test": np.array([0.9, 0.8]),
            "rmse_test": np.array([[0.1, 0.2], [0.3, 0.4]]),  # one value per part
        },
    )


def test_sweep_csv_keeps_list_cells_readable_by_the_csv_module(tmp_path):
    res = _result()
    path = tmp_path / "sweep.csv"
    res.save(path)
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["w_h"]) for r in rows] == [0.5, 0.6]
    assert [json.loads(r["rmse_test"]) for r in rows] == [[0.1, 0.2], [0.3, 0.4]]
    assert [float(r["auc_test"]) for r in rows] == [0.9, 0.8]
    with pytest.raises(FileExistsError, match=r"sweep\.csv: exists; pass overwrite=True"):
        res.save(path)
    res.save(path, overwrite=True)
    res.save(tmp_path / "sweep.json")
    assert json.loads((tmp_path / "sweep.json").read_text()) == res.rows()
