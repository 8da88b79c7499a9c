"""Several devices and several processes.

* :func:`solve_sharded` (:mod:`.sharded`): targets ``T`` (a ``jax.Array`` with a
  ``NamedSharding`` that splits its first axis over a 1-D mesh of devices) solved shard by
  shard, each on its own device, in one compiled SPMD program; the result's arrays are sharded
  the same way.
* :func:`solve_batch_on_devices` (:mod:`.devices`): a host array of targets split into pieces
  that run on the given devices at once (one thread per device), the answer of
  :func:`jaxik.solve_batch` on one device.
* :func:`initialize` / :func:`process_share` (:mod:`.processes`): start ``jax.distributed``
  from arguments, environment variables or a cluster launcher, and give each process its
  contiguous share of a target file.

On a CPU host, ``XLA_FLAGS=--xla_force_host_platform_device_count=D`` (set before jax is
imported) makes ``D`` host devices; one compiled solve runs on about one core, so several host
devices (or :func:`jaxik.solve_batch`'s worker threads) are the way to use every core.
Compilation is per device assignment: :func:`solve_sharded` compiles one program for the whole
mesh, :func:`solve_batch_on_devices` one program per device (once per process and shape).
"""

from .devices import solve_batch_on_devices
from .processes import initialize, process_count, process_index, process_share
from .sharded import is_sharded, solve_sharded

__all__ = ["solve_sharded", "solve_batch_on_devices", "is_sharded", "initialize",
           "process_share", "process_index", "process_count"]
