import os

import jax

jax.config.update("jax_enable_x64", True)

from jaxcell._config import enable_compilation_cache  # noqa: E402

enable_compilation_cache()

SHARED = os.path.join(os.path.dirname(__file__), "..", "..", "shared")
