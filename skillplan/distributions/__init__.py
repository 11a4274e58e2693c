"""Goal and belief distributions (paper Sec. 4), batched torch, torch.distributions style.

Every class exposes ``support_is_finite``: the losses refuse an I-projection onto a
goal whose density is zero somewhere (paper Sec. 5.2.4).
"""

from skillplan.distributions.bingham import (
    Bingham,
    bingham_log_normalizer,
    bingham_log_normalizer_derivatives,
    bingham_moment_derivatives,
)
from skillplan.distributions.classifier import GoalClassifier
from skillplan.distributions.dirac import Dirac
from skillplan.distributions.gaussian import Gaussian
from skillplan.distributions.mixture import GMM, Mixture
from skillplan.distributions.pose import PoseGaussianBingham, PoseMixture, join_pose, split_pose
from skillplan.distributions.truncated import TruncatedGaussian
from skillplan.distributions.uniform import Uniform

__all__ = [
    "GMM",
    "Bingham",
    "Dirac",
    "Gaussian",
    "GoalClassifier",
    "Mixture",
    "PoseGaussianBingham",
    "PoseMixture",
    "TruncatedGaussian",
    "Uniform",
    "bingham_log_normalizer",
    "bingham_log_normalizer_derivatives",
    "bingham_moment_derivatives",
    "join_pose",
    "split_pose",
]
