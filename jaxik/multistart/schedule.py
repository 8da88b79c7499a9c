"""How :func:`jaxik.solve_batch` splits a batch and runs the pieces: piece bounds, and the
threads that run them (one per worker, or one per device).

A target's answer does not depend on any of this (each piece is :func:`jaxik.solve` of that
piece, and a target's answer does not depend on the rest of its piece), so the split is a
matter of speed and memory only.
"""

from __future__ import annotations

import contextlib
import threading
from concurrent.futures import ThreadPoolExecutor

import jax

__all__ = ["MIN_PIECE", "POOL_CHUNK", "ENGINE_CHUNK", "pieces", "even_split", "on_device_of",
           "run_pieces"]

#: the default solver splits a batch across workers only into pieces of at least this size
MIN_PIECE = 256
#: default ``chunk_size`` of :func:`jaxik.solve_batch`: the default solver's pieces (measured
#: best of 2048 / 4096 / 8192 on PA10) and the generic engine's chunks
POOL_CHUNK = 8192
ENGINE_CHUNK = 4096


def pieces(n: int, chunk_size: int, workers: int, min_piece: int = MIN_PIECE) -> list:
    """``(start, stop)`` of the pieces a batch of ``n`` targets is solved in: at most
    ``chunk_size`` each, at least one per worker when each keeps ``min_piece`` targets, a
    multiple of ``workers`` pieces when there are more, and sizes as even as possible."""
    k = max(-(-n // chunk_size), min(workers, max(1, n // min_piece)))
    if k > workers:  # a whole number of rounds of the workers (never above chunk_size)
        k = min(-(-k // workers) * workers, n)
    return even_split(n, k)


def even_split(n: int, k: int) -> list:
    """``k`` contiguous ``(start, stop)`` ranges covering ``range(n)``, sizes differing by at
    most one (the first ``n % k`` one longer)."""
    base, extra = divmod(n, k)
    out, a = [], 0
    for i in range(k):
        b = a + base + (1 if i < extra else 0)
        out.append((a, b))
        a = b
    return out


def on_device_of(dev):
    """A context running uncommitted computations on ``dev`` (None: where they run anyway).
    Naming the device they run on anyway is skipped: the default device is part of jax's
    compile key, so naming it would compile again."""
    if dev is None:
        return contextlib.nullcontext()
    current = jax.config.jax_default_device
    if current is None:
        current = jax.local_devices()[0]
    if isinstance(current, str) or current != dev:
        return jax.default_device(dev)
    return contextlib.nullcontext()


def run_pieces(bounds, solve_piece, slots, on_done=None) -> list:
    """``solve_piece(a, b)`` for every ``(a, b)`` of ``bounds``, on one thread per slot
    (``slots``: devices, or None entries for threads on the default device); each thread takes
    the next piece when it finishes one. Returns the results in piece order;
    ``on_done(result, a, b)`` is called once per piece as it finishes (under a lock)."""
    out = [None] * len(bounds)
    lock = threading.Lock()
    queue = list(range(len(bounds)))

    def run(i, slot):
        a, b = bounds[i]
        with on_device_of(slot):
            r = solve_piece(a, b)
        out[i] = r
        if on_done is not None:
            with lock:
                on_done(r, a, b)

    if len(slots) == 1 or len(bounds) == 1:
        for i in queue:
            run(i, slots[0])
        return out

    def worker(slot):
        while True:
            with lock:
                if not queue:
                    return
                i = queue.pop(0)
            run(i, slot)

    with ThreadPoolExecutor(max_workers=min(len(slots), len(bounds))) as ex:
        for f in [ex.submit(worker, s) for s in slots[:len(bounds)]]:
            f.result()
    return out
