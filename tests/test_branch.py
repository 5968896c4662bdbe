"""``ladjax._branch``: a branch that keeps its operand in place, or a select."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ladjax._branch import as_selects, cond_or_keep


def _fn(o):
    return {"a": o["a"] * 2.0 + 1.0, "n": o["n"] + 1}, o["a"].sum()


def _run(pred, operand):
    return jax.vmap(lambda p, o: cond_or_keep(p, _fn, o))(pred, operand)


def _jaxpr(pred, operand) -> str:
    # a new function each time: JAX caches traces by function, and the mode acts at trace
    # time only
    return str(jax.make_jaxpr(lambda p, o: _run(p, o))(pred, operand))


def test_selects_equal_the_branch_and_leave_no_control_flow():
    pred = jnp.array([True, False, True])
    operand = {"a": jnp.arange(6.0).reshape(3, 2), "n": jnp.zeros(3, jnp.int32)}
    (out, aux) = _run(pred, operand)
    np.testing.assert_array_equal(out["a"], [[1.0, 3.0], [2.0, 3.0], [9.0, 11.0]])
    np.testing.assert_array_equal(out["n"], [1, 0, 1])
    np.testing.assert_array_equal(aux, [1.0, 0.0, 9.0])  # zeros where not taken
    with as_selects():
        jaxpr = _jaxpr(pred, operand)
        out_s, aux_s = _run(pred, operand)
    assert "while" not in jaxpr and "cond" not in jaxpr
    assert "while" in _jaxpr(pred, operand)  # the mode ends with the block
    for a, b in zip(jax.tree.leaves((out, aux)), jax.tree.leaves((out_s, aux_s)), strict=True):
        np.testing.assert_array_equal(a, b)
