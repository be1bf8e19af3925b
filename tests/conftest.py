"""Test-session setup: two host CPU devices, so sharded code is tested on a real 2-device mesh.

Must run before JAX starts its backend (pytest imports conftest first). Unsharded code still runs
on device 0 exactly as before.
"""

import os

os.environ.setdefault("MPLBACKEND", "Agg")  # no display in tests; the library forces no backend

flags = os.environ.get("XLA_FLAGS", "")
if "xla_force_host_platform_device_count" not in flags:
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count=2".strip()
