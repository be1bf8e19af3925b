"""benchmarks/profile_step.py's attribution: XLA thunks -> the jaxdt source lines that made them."""

import pathlib
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
import profile_step  # noqa: E402


def _inner(x):
    return jnp.sin(x) * 3.0


def _outer(x):
    return _inner(x) + jnp.cos(x).sum()


def test_stack_frames_give_whole_call_chains():
    fn = jax.jit(_outer)
    hlo = fn.lower(jnp.ones(8)).compile().as_text()
    inst, chains = profile_step.stack_frames(hlo)
    assert inst, "no instruction carries a stack frame"
    funcs = [[f.split(":")[1] for f in chains[fid]] for fid in set(inst.values())]
    # the sine comes from _inner, called from _outer: the chain names both, innermost first
    assert any(c[:2] == ["_inner", "_outer"] for c in funcs), funcs
    assert all(c[0] != "_inner" or "_outer" in c for c in funcs)
