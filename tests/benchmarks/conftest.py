"""The tiny surrogate checkpoint fixture of the wind tests, for benchmarks that load a surrogate."""

from tests.wind.conftest import tiny_checkpoint

__all__ = ["tiny_checkpoint"]
