from . import _config  # noqa: F401
