"""jax's persistent compilation cache for jaxik's programs, in the user's cache directory.

The first call of the default solver compiles its program (a few seconds on a CPU); with the
cache on, a later process loads the compiled program from disk instead. The library never
turns it on by itself (a library does not change global jax configuration); the command
line does, and an application opts in with one call::

    import jaxik
    jaxik.enable_compilation_cache()          # ~/.cache/jaxik/xla, or $JAXIK_CACHE_DIR

Concurrent processes may share the folder: jax writes one file per program and reads it back
whole, and an entry another process is still writing is read as a miss (jax warns and
compiles). A folder that cannot be written (a read-only home) is reported once and the cache
stays off.
"""

from __future__ import annotations

import os
import warnings

import jax

__all__ = ["default_cache_dir", "enable_compilation_cache"]


def default_cache_dir() -> str:
    """``$JAXIK_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxik/xla``, else ``~/.cache/jaxik/xla``."""
    env = os.environ.get("JAXIK_CACHE_DIR")
    if env:
        return os.path.abspath(os.path.expanduser(env))
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(os.path.abspath(base), "jaxik", "xla")


def enable_compilation_cache(path=None, *, min_compile_time_s: float = 0.5) -> str | None:
    """Turn on jax's persistent compilation cache in ``path`` (default
    :func:`default_cache_dir`) for programs that take at least ``min_compile_time_s`` seconds
    to compile; returns the folder in use, or None where it cannot be written (a warning says
    why). A cache folder the application already configured (``jax_compilation_cache_dir``)
    is kept when ``path`` is None. Call it before the first solve; it is process-wide (it sets
    jax's configuration)."""
    current = jax.config.jax_compilation_cache_dir
    if path is None and current:
        return current
    if isinstance(min_compile_time_s, bool) or not isinstance(min_compile_time_s, (int, float)) \
            or not min_compile_time_s >= 0:
        raise ValueError(f"min_compile_time_s must be a number >= 0, got {min_compile_time_s!r}")
    folder = os.path.abspath(os.path.expanduser(os.fspath(path))) if path is not None else \
        default_cache_dir()
    try:
        os.makedirs(folder, exist_ok=True)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError("not writable")
    except OSError as exc:
        warnings.warn(f"jaxik: the compilation cache folder {folder} cannot be used ({exc}); "
                      f"compiling without a persistent cache", stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    return folder
