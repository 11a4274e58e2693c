"""Type aliases shared across the package."""

from __future__ import annotations

import torch

Shape = torch.Size | list[int] | tuple[int, ...]
"""What ``torch.distributions`` accepts as a sample or batch shape."""
