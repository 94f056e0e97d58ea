import gc
import os

import jax
import pytest

jax.config.update("jax_enable_x64", True)

from jaxcell._config import enable_compilation_cache  # noqa: E402

enable_compilation_cache()

SHARED = os.path.join(os.path.dirname(__file__), "..", "..", "shared")


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's in-memory compiled programs after each test module. A full run otherwise
    accumulates hundreds of large executables; at the 266th test the process aborted inside
    XLA while serialising one for the persistent cache (it passes on its own). Programs are
    recompiled from the persistent cache when a later module needs them."""
    yield
    jax.clear_caches()
    gc.collect()
