"""Checkpoints of the full PPO training state (orbax).

    train = make_train(config, env, env_params)
    runner, metrics = train.run(train.init(key), 50)
    checkpoint.save("ckpt/50", runner)
    # ... later, in another process:
    like = checkpoint.template(train, key)              # shapes only, nothing is run
    runner = checkpoint.restore("ckpt/50", like)
    runner, more = train.run(runner, 50)                # == the uninterrupted run's updates 50..99

The ``RunnerState`` is saved whole: network parameters, both Adam states (their step counts
drive the LR schedule), the step and update counters, the RNG key, the batched env state and
observations, the running episode statistics, and the traced env params if ``train`` got any.
PRNG keys must be raw ``uint32`` arrays (``jax.random.PRNGKey``), not typed ``jax.random.key``.
"""

from __future__ import annotations

import pathlib
from typing import Any

import jax
import numpy as np


def checkpointer():
    """An orbax StandardCheckpointer local to this process.

    In a multi-process run orbax would otherwise make every save/restore a barrier of all
    processes; ours hold host (NumPy) values that are the same everywhere, written by process 0
    alone (``jaxdt.parallel.is_primary``) and read by each process on resume.
    """
    import orbax.checkpoint as ocp

    me = jax.process_index()
    options = ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
    return ocp.StandardCheckpointer(multiprocessing_options=options)


def _to_saveable(tree: Any) -> Any:
    """Leaves as NumPy arrays (Python scalars in env params/state become 0-d arrays)."""
    return jax.tree.map(np.asarray, jax.device_get(tree))


def save(path, runner: Any) -> pathlib.Path:
    """Write ``runner`` (a ``RunnerState`` or any pytree of arrays) to the directory ``path``
    (overwritten if it exists). Returns the absolute path."""
    path = pathlib.Path(path).resolve()
    ckpt = checkpointer()
    ckpt.save(path, _to_saveable(runner), force=True)
    ckpt.wait_until_finished()
    return path


def restore(path, like: Any) -> Any:
    """Read a checkpoint written by ``save`` into the structure of ``like``.

    ``like`` gives the pytree structure, shapes and dtypes: a real ``RunnerState``, or the
    abstract one from ``template`` (``jax.ShapeDtypeStruct`` leaves). Leaves come back as jax
    arrays with ``like``'s dtypes; Python-scalar leaves of ``like`` come back as Python scalars.
    """
    leaves, treedef = jax.tree.flatten(like)
    abstract = [
        jax.ShapeDtypeStruct(np.shape(x), x.dtype if hasattr(x, "dtype") else np.asarray(x).dtype)
        for x in leaves
    ]
    target = jax.tree.unflatten(treedef, abstract)
    restored = checkpointer().restore(pathlib.Path(path).resolve(), target)
    out = []
    for template_leaf, value in zip(leaves, jax.tree.leaves(restored), strict=True):
        if isinstance(template_leaf, bool | int | float):
            out.append(type(template_leaf)(np.asarray(value)))
        else:
            out.append(jax.numpy.asarray(value, dtype=template_leaf.dtype))
    return jax.tree.unflatten(treedef, out)


def template(train, key: jax.Array, params_of_env=None, init_params=None) -> Any:
    """The abstract ``RunnerState`` of ``train.init(key, ...)`` (shapes only; nothing runs)."""
    return jax.eval_shape(train.init, key, params_of_env, init_params)


__all__ = ["checkpointer", "restore", "save", "template"]
