"""Type aliases used in the annotations of the public API (for readers and type checkers; nothing here is
checked at run time)."""

from __future__ import annotations

import os

import numpy.typing as npt

__all__ = ["ArrayLike", "PathLike"]

ArrayLike = npt.ArrayLike
"""Anything :func:`numpy.asarray` accepts."""

PathLike = str | os.PathLike
"""A file name: a string or a path-like object."""
