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


NOTEBOOKS = os.path.join(os.path.dirname(__file__), "..", "notebooks")


@pytest.fixture
def run_notebook(monkeypatch, tmp_path):
    """Run a notebook's code cells top to bottom in one namespace, as a kernel would, at small
    settings (``JAXCELL_NOTEBOOK_SMALL=1``) in a temporary folder; its own assertions must hold."""
    import json

    def run(name: str) -> dict:
        monkeypatch.setenv("JAXCELL_NOTEBOOK_SMALL", "1")
        monkeypatch.setenv("MPLBACKEND", "Agg")
        monkeypatch.setenv("JAXCELL_REPO_ROOT", os.path.dirname(os.path.abspath(NOTEBOOKS)))  # the checkout
        monkeypatch.chdir(tmp_path)  # anything a notebook writes stays out of the checkout
        with open(os.path.join(NOTEBOOKS, name)) as f:
            cells = json.load(f)["cells"]
        namespace = {"__name__": "__main__"}
        for i, cell in enumerate(cells):
            if cell["cell_type"] != "code":
                continue
            try:
                exec(compile("".join(cell["source"]), f"{name}[cell {i}]", "exec"), namespace)
            except Exception as exc:
                raise AssertionError(f"{name}, cell {i} failed: {type(exc).__name__}: {exc}") from exc
        return namespace

    return run
