"""A skill-effect model's architecture (:class:`ModelSpec`), stored in every checkpoint.

Without torch, so that ``skillplan train`` checks an architecture (and its size)
before loading it; the models are :mod:`skillplan.skills.model.networks`.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Any

from skillplan._checks import check_choice, check_positive_int
from skillplan.skills.model.feature_names import NUM_FEATURES

__all__ = ["MAX_PARAMETERS", "MDN_PER_COMPONENT", "MODEL_KINDS", "REGRESSOR_OUTPUTS", "ModelSpec"]

MODEL_KINDS = ("mdn", "regressor")
MDN_PER_COMPONENT = 1 + 3 + 6 + 21
"""MDN outputs per component: logit, mean translation, 6D rotation, 6x6 Cholesky factor."""
REGRESSOR_OUTPUTS = 9
"""Point regressor outputs: translation and 6D rotation."""
MAX_PARAMETERS = 10**8
"""Largest model trained or loaded: 400 MB of float32 weights, with AdamW's two moment
buffers and the gradient 1.6 GB, and ~300 times the parameters of the shipped model
(two layers of 256); at least 300 times as many as 360,000 training rows can fit.
``--components 1e6`` or ``hidden = [1e5, 1e5]`` would need tens of GB."""


@dataclass(frozen=True)
class ModelSpec:
    """Architecture of a skill-effect model (stored in every checkpoint).

    Attributes:
        kind: ``"mdn"`` or ``"regressor"``.
        components: mixture components ``K`` (1 for the regressor).
        hidden: hidden layer widths (App. E.3: two of 256, ReLU).
        min_translation_std: floor (m) on each component's translation scale.
        min_rotation_std: floor (rad) on each component's rotation scale. The
            no-op rows (App. E.4) are exact, so without floors the NLL would be
            unbounded below; the floors are the resolution of the density.
    """

    kind: str = "mdn"
    components: int = 2
    hidden: tuple[int, ...] = (256, 256)
    min_translation_std: float = 1e-3
    min_rotation_std: float = 1e-2

    def __post_init__(self) -> None:
        check_choice("model", self.kind, MODEL_KINDS)
        check_positive_int("components", self.components)
        if self.kind == "regressor" and self.components != 1:
            raise ValueError("a regressor has no components; use --components 1 or --model mdn")
        if (
            not isinstance(self.hidden, tuple)
            or not self.hidden
            or any(isinstance(h, bool) or not isinstance(h, int) or h <= 0 for h in self.hidden)
        ):
            raise ValueError(f"hidden must be positive layer widths, got {self.hidden!r}")
        for name in ("min_translation_std", "min_rotation_std"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number, got {type(value).__name__} {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        if self.parameters > MAX_PARAMETERS:
            raise ValueError(
                f"a model with components {self.components} and hidden {list(self.hidden)} has "
                f"{self.parameters:.3g} parameters, more than the {MAX_PARAMETERS:.0e} that fit "
                "(weights, gradients and AdamW state)"
            )

    @property
    def out_features(self) -> int:
        """Width of the network's output layer."""
        if self.kind == "mdn":
            return self.components * MDN_PER_COMPONENT + 1
        return REGRESSOR_OUTPUTS

    @property
    def parameters(self) -> int:
        """Number of weights and biases of the MLP (``NUM_FEATURES -> hidden -> outputs``)."""
        sizes = [NUM_FEATURES, *self.hidden, self.out_features]
        return sum((a + 1) * b for a, b in itertools.pairwise(sizes))

    @classmethod
    def from_dict(cls, data: Any) -> ModelSpec:
        """Inverse of ``dataclasses.asdict`` (lists back to tuples); every field required.

        A missing field is refused rather than filled with its default: the scale
        floors of a checkpoint change its density (and the plans made with it).
        """
        if not isinstance(data, dict):
            raise ValueError(f"not a model architecture: a {type(data).__name__}, not a table")
        names = {f.name for f in dataclasses.fields(cls)}
        missing, unknown = sorted(names - set(data)), sorted(set(data) - names)
        if missing or unknown:
            raise ValueError(f"not a model architecture: missing {missing}, unknown {unknown}")
        if not isinstance(data["hidden"], list | tuple):
            raise ValueError(f"not a model architecture: hidden is {data['hidden']!r}")
        try:
            return cls(**{**data, "hidden": tuple(data["hidden"])})
        except TypeError as err:
            raise ValueError(f"not a model architecture: {err}") from err
