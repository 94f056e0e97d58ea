"""Process-wide JAX settings: float64 and the persistent compilation cache."""

import os

import jax

jax.config.update("jax_enable_x64", True)


def enable_compilation_cache(path: str | None = None) -> str:
    """Turn on JAX's persistent compilation cache (default ``~/.cache/jaxcell/jax``)."""
    path = path or os.environ.get(
        "JAXCELL_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "jaxcell", "jax")
    )
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return path
