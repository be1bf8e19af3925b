"""Devices and processes: one mesh over every device of every process, batch axes sharded on it.

JAX's runtime is the distributed engine. A run builds one 1-D ``Mesh`` (axis ``"batch"``) over
``jax.devices()`` -- all devices of all processes after ``initialize`` -- and the compiled code
shards its batch axes (envs, seeds, scenarios) over it with ``NamedSharding``; parameters are
replicated; XLA inserts the collectives (the gradient all-reduce is the partitioner's psum of a
batch-sharded loss). Nothing here sends bytes itself.

    mesh = parallel.make_mesh()                               # 1 CPU device, 2 host devices, a GPU...
    train = ppo.make_train(cfg, env, params, mesh=mesh)       # envs sharded over the mesh

Single process: ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` gives 2 CPU devices (one
per core). Several processes/hosts: ``initialize(...)`` first (gloo collectives on CPU).
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

BATCH = "batch"
ENV_COORDINATOR = "JAXDT_COORDINATOR_ADDRESS"
ENV_NUM_PROCESSES = "JAXDT_NUM_PROCESSES"
ENV_PROCESS_ID = "JAXDT_PROCESS_ID"


def make_mesh(devices=None) -> Mesh:
    """A 1-D mesh (axis ``"batch"``) over ``devices`` (default: every device of every process)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.array(devices), (BATCH,))


def batch_sharding(mesh: Mesh, axis: int = 0) -> NamedSharding:
    """Shard array axis ``axis`` over the mesh, every other axis whole."""
    return NamedSharding(mesh, PartitionSpec(*([None] * axis), BATCH))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def constrain_batch(tree: Any, mesh: Mesh | None, axis: int = 0) -> Any:
    """Inside jit: lay out every leaf's ``axis`` over the mesh (a no-op without a mesh).

    Leaves with fewer than ``axis + 1`` dimensions (scalars of a carry) are replicated.
    """
    if mesh is None:
        return tree

    def one(x):
        spec = batch_sharding(mesh, axis) if np.ndim(x) > axis else replicated(mesh)
        return jax.lax.with_sharding_constraint(x, spec)

    return jax.tree.map(one, tree)


def constrain_replicated(tree: Any, mesh: Mesh | None) -> Any:
    if mesh is None:
        return tree
    return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, replicated(mesh)), tree)


def check_divisible(name: str, value: int, mesh: Mesh | None) -> None:
    """A batch axis must split evenly over the mesh: a clear error naming the setting if not."""
    if mesh is not None and value % mesh.size:
        raise ValueError(
            f"{name}={value} must be a multiple of the number of devices ({mesh.size}) it is sharded over"
        )


def put_replicated(tree: Any, mesh: Mesh) -> Any:
    """Host values (the same on every process) -> global arrays replicated over the mesh."""
    sharding = replicated(mesh)

    def one(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    return jax.tree.map(one, tree)


def to_host(tree: Any) -> Any:
    """Global (possibly multi-process) arrays -> NumPy on every process.

    A fully replicated array is read from this process's own copy; a sharded one is gathered
    from all processes (``multihost_utils.process_allgather``, an XLA collective).
    """
    from jax.experimental import multihost_utils

    def one(x):
        if not isinstance(x, jax.Array):
            return np.asarray(x)
        if x.is_fully_addressable:
            return np.asarray(x)
        if x.is_fully_replicated:
            return np.asarray(x.addressable_data(0))
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))

    return jax.tree.map(one, tree)


def is_primary() -> bool:
    """The process that writes run folders, checkpoints and progress (process 0)."""
    return jax.process_index() == 0


def initialize(
    coordinator_address: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    *,
    heartbeat_timeout_s: int = 30,
    initialization_timeout_s: int = 120,
) -> None:
    """Join a multi-process run (``jax.distributed.initialize``); CPU collectives over gloo.

    Arguments left ``None`` come from ``JAXDT_COORDINATOR_ADDRESS``, ``JAXDT_NUM_PROCESSES`` and
    ``JAXDT_PROCESS_ID``, and if those are unset too, from JAX's own cluster detection (Slurm,
    Open MPI, cloud TPU). A peer that dies is noticed within ``heartbeat_timeout_s``: the
    coordination service then stops every other process with an error instead of letting it
    wait in a collective forever.
    """
    coordinator_address = coordinator_address or os.environ.get(ENV_COORDINATOR)
    if num_processes is None and os.environ.get(ENV_NUM_PROCESSES):
        num_processes = _int_env(ENV_NUM_PROCESSES)
    if process_id is None and os.environ.get(ENV_PROCESS_ID):
        process_id = _int_env(ENV_PROCESS_ID)
    if num_processes is not None and num_processes < 1:
        raise ValueError(f"num_processes={num_processes} must be >= 1")
    if process_id is not None and num_processes is not None and not 0 <= process_id < num_processes:
        raise ValueError(f"process_id={process_id} must be in [0, num_processes={num_processes})")
    # Only the CPU backend reads this (GPUs use NCCL); asking for the backend here would start
    # it, which must not happen before initialize.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=coordinator_address,
        num_processes=num_processes,
        process_id=process_id,
        heartbeat_timeout_seconds=heartbeat_timeout_s,
        initialization_timeout=initialization_timeout_s,
    )
    if jax.process_count() > 1:
        # The first cross-process collective sets up gloo's context, and gloo waits only 30 s
        # for every process to arrive there. Left to the first training program, that comes
        # after each process's own checkpoint load, tracing and compiling, which on a loaded
        # machine differ by more than that; here the processes have just met in initialize.
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("jaxdt.parallel.initialize")


def _int_env(name: str) -> int:
    value = os.environ[name]
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"environment variable {name}={value!r} must be an integer") from None


__all__ = [
    "BATCH",
    "batch_sharding",
    "check_divisible",
    "constrain_batch",
    "constrain_replicated",
    "initialize",
    "is_primary",
    "make_mesh",
    "put_replicated",
    "replicated",
    "to_host",
]
