"""Contact stability: tactile features, the logistic-regression classifier and its dataset.

Data flow: TactileFrame history --> :class:`FeatureExtractor` (a window of N frames) -->
:class:`StabilityClassifier` (numpy logistic regression) --> :class:`qpfinger.types.Stability`
(p, y). The dataset generator (:mod:`qpfinger.stability.dataset`, MuJoCo) and the training
code (:mod:`qpfinger.stability.training`, scikit-learn) are imported on demand.
"""

from qpfinger.stability.classifier import (
    DEFAULT_MODEL_PATH,
    MODEL_FORMAT,
    MODEL_FORMAT_VERSION,
    StabilityClassifier,
    StabilityModel,
)
from qpfinger.stability.features import (
    FEATURE_SCHEMA,
    FEATURE_SCHEMA_NAME,
    FEATURE_SCHEMA_VERSION,
    FeatureExtractor,
    FeatureSettings,
)

__all__ = [
    "DEFAULT_MODEL_PATH",
    "FEATURE_SCHEMA",
    "FEATURE_SCHEMA_NAME",
    "FEATURE_SCHEMA_VERSION",
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "FeatureExtractor",
    "FeatureSettings",
    "StabilityClassifier",
    "StabilityModel",
]
