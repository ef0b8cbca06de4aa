"""Type aliases shared across the core."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeAlias

import numpy as np

Floats: TypeAlias = Sequence[float] | np.ndarray[Any, Any]
"""A sequence of floats or a 1-D numpy array (positions in m, angles in rad)."""
