"""Unit conversions, in one place. Data and computations are SI; docs and plots may
show millimetres and grams."""

MILLIMETRE = 1e-3
"""One millimetre in metres."""
GRAM = 1e-3
"""One gram in kilograms."""


def to_mm(metres):
    """Metres -> millimetres."""
    return metres / MILLIMETRE


def from_mm(millimetres):
    """Millimetres -> metres."""
    return millimetres * MILLIMETRE


def to_g(kilograms):
    """Kilograms -> grams."""
    return kilograms / GRAM


def from_g(grams):
    """Grams -> kilograms."""
    return grams * GRAM


__all__ = ["GRAM", "MILLIMETRE", "from_g", "from_mm", "to_g", "to_mm"]
