"""The DEM stage's error type (a leaf module: the library wrapper and the deck runner share it)."""

__all__ = ["DemError"]


from multiscale.errors import DemError  # noqa: E402,F401 - one class for the whole package (multiscale.errors)
