"""Training and evaluation of the contact-stability classifier (scikit-learn at training only).

Training (:func:`train`): the features of every labelled frame whose window is full
(:func:`dataset_features`) feed a ``Pipeline(StandardScaler, LogisticRegression)``. The
episodes are split BY EPISODE (``GroupShuffleSplit``): no frame of a test episode is seen in
training. The episodes whose object or friction is held out (``heldout`` in the dataset's
metadata: a shape and a friction band never used for training) are scored apart. The fitted
pipeline is exported to the transparent :class:`~qpfinger.stability.classifier.StabilityModel`.

Evaluation (:func:`evaluate_model`) runs the production path: a
:class:`~qpfinger.stability.classifier.StabilityClassifier` (numpy, streaming) over every
frame of every episode, as in the control loop, and scores the labelled frames:

* ``accuracy``, ``balanced_accuracy`` (mean of the recalls of both classes), ``roc_auc`` (of
  p), ``unstable_recall`` (share of unstable frames given y = 0), ``stable_precision`` (share
  of y = 1 outputs that are stable: a false "stable" lets force control run on a slipping
  contact) and ``stable_recall`` (share of stable frames given y = 1: a false "unstable"
  interrupts force control during stable pressing) on the held-out EPISODES;
* ``heldout_object_accuracy`` (and its balanced accuracy) on the held-out objects/frictions;
* ``latency_ms_median``: for each ground-truth onset of slip or loss in the held-out episodes
  (see :mod:`qpfinger.stability.dataset`), the time from the onset to the ``received`` time of
  the first frame sampled at or after the onset that gives y = 0; an onset with no y = 0
  before the contact is stable again (or the episode ends) is missed (``n_missed_onsets``);
* ``n_train``, ``n_test``: labelled frames in the training and test episodes.

Limits of what the simulated sensor can tell
--------------------------------------------
The simulated uSkin (:class:`qpfinger.tactile.XelaSensor`) maps the contact forces and their
location on the pad to the taxel readings, plus a stick-slip vibration on the shear axes
(``slip_vibration``) whose amplitude is a fraction of the tangential load, rising from 0 at
0.5 mm/s to full at 2 mm/s. Two kinds of frames remain hard, and make most of the errors:

* slow slides near the 1 mm/s label threshold with a light tangential load (after a friction
  drop, the friction force left is small): the vibration is a fraction of a small load, near
  the noise, and the footprint on the pad does not move. The sensor's response is continuous
  in the sliding speed while the label jumps at 1 mm/s. (With MuJoCo's no-slip solver a
  contact inside the friction cone no longer creeps at 0.5-1 mm/s, so stable frames no
  longer sit at the threshold; the slides past the cone still start from 0.)
* the first frames after a change of the label (slip starting or ending, re-contact), which
  the window has not seen yet.

Errors cluster by episode (a slide that is missed is missed for its whole duration), so the
figures of a small evaluation set move by about a point from one set of episodes to another.
The bundled model misclassifies 0.8 % of the 10 141 full-window frames of its test episodes
and 1.7 % of ``eval_small``'s (``qpfinger/stability/models/README.md``); before the no-slip
solver, of 241 errors on the test frames, 92 were within 10 ms of a label change, 79 slides
at 1-2 mm/s called stable and 23 stable frames creeping at 0.5-1 mm/s.

The training episodes are driven by a smooth force law. In the closed loop a controller's own
force fluctuations shake the shear of the loaded taxels too, and can read as stick-slip (the
paper's law on a calibrated fingertip against a sphere: see ``docs/tactile.md``).
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpfinger.exceptions import ConfigError
from qpfinger.resources import package_version
from qpfinger.stability.classifier import StabilityClassifier, StabilityModel
from qpfinger.stability.dataset import StabilityDataset
from qpfinger.stability.features import N_FEATURES, FeatureExtractor, FeatureSettings
from qpfinger.types import FloatArray

EVALUATION_KEYS: tuple[str, ...] = (
    "accuracy",
    "balanced_accuracy",
    "roc_auc",
    "unstable_recall",
    "heldout_object_accuracy",
    "latency_ms_median",
    "n_train",
    "n_test",
)
"""The keys of the evaluation that the issue asks for (the dict holds a few more)."""

TARGETS: dict[str, tuple[str, float]] = {
    "accuracy": (">=", 0.98),
    "balanced_accuracy": (">=", 0.97),
    "heldout_object_accuracy": (">=", 0.95),
    "latency_ms_median": ("<=", 20.0),
}
"""The project's targets (the paper reports 95.5 % accuracy on unseen data)."""


@dataclass(frozen=True)
class TrainSettings:
    """How :func:`train` fits and splits.

    Attributes:
        seed: seed of the episode split [-].
        test_size: share of the (not held-out) episodes kept for testing [-].
        C: inverse L2 regularisation strength of the logistic regression [-].
        class_weight: None (every frame weighs the same, the paper's plain logistic
            regression), "balanced" (both classes weigh the same in the fit, each frame by the
            inverse of its class's share; unstable frames are about a third of the labelled
            ones) or a number w > 0: each unstable frame weighs w, each stable one 1.
        features: feature extractor settings.

    How C and the class weight of the bundled model were chosen: by 5-fold cross-validation
    grouped by episode (``GroupKFold``) on the 277 TRAINING episodes of the default recipe
    only (not its test episodes, not the evaluation set), features of schema version 3:

    ==================  =============  ==================
    class weight, C     CV accuracy    CV balanced acc.
    ==================  =============  ==================
    None, 0.01          97.56 %        97.21 %
    None, 0.1           97.84 %        97.56 %
    None, 1             97.89 %        97.60 %
    None, 10            97.89 %        97.60 %
    1.5, 1              97.95 %        97.85 %
    1.5, 10             97.95 %        97.84 %
    "balanced", 1       97.87 %        97.86 %
    "balanced", 10      97.87 %        97.87 %
    ==================  =============  ==================

    (Schema version 2, None, C = 1: 97.82 % and 97.50 %.) C matters little from 1 on (45 000
    training frames against 16 coefficients), so C = 1. Weighting the unstable frames (1.5,
    or "balanced": about 1.9) raises the balanced accuracy by about 0.25 point (and the
    accuracy by 0.05 point with 1.5), but in the closed loop it adds false "unstable" during
    stable pressing (the controller's own force fluctuations read a little like stick-slip):
    with the QP controller on the default and regression suites, the share of the ticks of
    stable contact called unstable goes from 2.3 % and 1.7 % without weights to 2.7 % and
    2.4 % with 1.5 and 3.0 % and 3.1 % with "balanced" (schema version 2 without weights:
    2.3 % and 0.5 %). The bundled model takes no class weight. More episodes do not help:
    with 1000 generated episodes (457 for training) the evaluation set's accuracy is 97.5 %
    (97.6 % with 600), and a learning curve over 114 to 457 training episodes (schema
    version 2) is flat on their test episodes; the model is limited by what the features
    tell, not by the data.
    """

    seed: int = 0
    test_size: float = 0.25
    C: float = 1.0
    class_weight: str | float | None = None
    features: FeatureSettings = field(default_factory=FeatureSettings)

    def __post_init__(self) -> None:
        if not (0.0 < self.test_size < 1.0):
            raise ConfigError(f"test_size must be in (0, 1), got {self.test_size}")
        if not (self.C > 0 and math.isfinite(self.C)):
            raise ConfigError(f"C must be > 0, got {self.C}")
        cw = self.class_weight
        if isinstance(cw, bool) or not (
            cw is None
            or cw == "balanced"
            or (isinstance(cw, int | float) and math.isfinite(cw) and cw > 0)
        ):
            raise ConfigError(f"class_weight must be None, 'balanced' or a number > 0, got {cw!r}")

    def sklearn_class_weight(self) -> str | dict[int, float] | None:
        """The class weight in scikit-learn's form (class 0 = unstable, 1 = stable)."""
        cw = self.class_weight
        if cw is None or isinstance(cw, str):
            return cw
        return {0: float(cw), 1: 1.0}


@dataclass
class TrainResult:
    """What :func:`train` returns.

    Attributes:
        model: the exported transparent model.
        pipeline: the fitted scikit-learn pipeline (same parameters).
        train_ids, test_ids, heldout_ids: the episodes of each part.
        evaluation: :func:`evaluate_model` on the test and held-out parts.
    """

    model: StabilityModel
    pipeline: Any
    train_ids: list[int]
    test_ids: list[int]
    heldout_ids: list[int]
    evaluation: dict[str, Any]


def episode_features(
    extractor: FeatureExtractor, counts: FloatArray, timestamps: FloatArray
) -> tuple[FloatArray, np.ndarray]:
    """Features of every frame of one episode whose window is full.

    Returns:
        (features (n_frames, n_features) with NaN rows where the window is not full,
        mask of the full rows).
    """
    extractor.reset()
    n = counts.shape[0]
    X = np.full((n, N_FEATURES), np.nan)
    ok = np.zeros(n, dtype=bool)
    C = np.asarray(counts, dtype=float)
    for i in range(n):
        extractor.push(C[i], float(timestamps[i]))
        if extractor.ready:
            X[i] = extractor.feature_list()
            ok[i] = True
    return X, ok


def dataset_features(
    ds: StabilityDataset, ids: list[int] | set[int], settings: FeatureSettings
) -> tuple[FloatArray, np.ndarray, np.ndarray]:
    """Features, labels and episode ids of the labelled, full-window frames of some episodes."""
    keep = {int(i) for i in ids}
    fingers = ds.episode_finger()
    extractors: dict[str, FeatureExtractor] = {}
    Xs, ys, gs = [], [], []
    A = ds.arrays
    for eid, sl in ds.episode_slices().items():
        if eid not in keep:
            continue
        f = fingers[eid]
        if f not in extractors:
            extractors[f] = FeatureExtractor.for_finger(f, settings)
        X, ok = episode_features(extractors[f], A["counts"][sl], A["timestamp"][sl])
        lab = A["label"][sl]
        m = ok & (lab >= 0)
        Xs.append(X[m])
        ys.append(lab[m].astype(int))
        gs.append(np.full(int(m.sum()), eid))
    if not Xs:
        raise ConfigError("no episodes selected: nothing to train or score")
    return np.concatenate(Xs), np.concatenate(ys), np.concatenate(gs)


def split_episodes(
    ds: StabilityDataset, test_size: float, seed: int
) -> tuple[list[int], list[int], list[int]]:
    """(train, test, held-out) episode ids: held-out objects/frictions apart, the rest split
    by episode with ``GroupShuffleSplit``."""
    from sklearn.model_selection import GroupShuffleSplit

    held = sorted(ds.heldout_ids())
    rest = np.array(sorted(set(ds.episode_ids().tolist()) - set(held)))
    if rest.size < 2:
        raise ConfigError("the dataset needs at least 2 episodes outside the held-out objects")
    gss = GroupShuffleSplit(n_splits=1, test_size=test_size, random_state=seed)
    tr, te = next(gss.split(rest, groups=rest))
    return sorted(rest[tr].tolist()), sorted(rest[te].tolist()), held


def fit_pipeline(X: FloatArray, y: np.ndarray, settings: TrainSettings) -> Any:
    """Fit ``Pipeline(StandardScaler, LogisticRegression)``."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    if len(np.unique(y)) < 2:
        raise ConfigError("the training frames hold only one class: generate more episodes")
    pipe = Pipeline(
        [
            ("scaler", StandardScaler()),
            (
                "logistic",
                LogisticRegression(
                    C=settings.C,
                    class_weight=settings.sklearn_class_weight(),
                    max_iter=5000,
                    random_state=settings.seed,
                ),
            ),
        ]
    )
    pipe.fit(X, y)
    return pipe


def model_from_pipeline(
    pipe: Any,
    settings: FeatureSettings,
    metadata: dict[str, Any] | None = None,
    sample_period: float = 1.0 / 150.0,
) -> StabilityModel:
    """Export a fitted pipeline to the transparent model (class 1 = stable)."""
    scaler = pipe.named_steps["scaler"]
    lr = pipe.named_steps["logistic"]
    if list(lr.classes_) != [0, 1]:
        raise ConfigError(f"the classifier must have classes [0, 1], got {list(lr.classes_)}")
    return StabilityModel(
        features=settings,
        mean=np.asarray(scaler.mean_, dtype=float),
        scale=np.asarray(scaler.scale_, dtype=float),
        coef=np.asarray(lr.coef_[0], dtype=float),
        intercept=float(lr.intercept_[0]),
        sample_period=sample_period,
        max_gap=2.5 * sample_period,
        stale_after=3.0 * sample_period,
        metadata=dict(metadata or {}),
    )


def versions() -> dict[str, str]:
    """Versions of the software that trained a model."""
    import sklearn

    return {
        "qpfinger": package_version("qpfinger"),
        "scikit-learn": sklearn.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def run_classifier(
    model: StabilityModel, ds: StabilityDataset, ids: list[int] | set[int]
) -> dict[int, tuple[FloatArray, np.ndarray]]:
    """(p, y) of every frame of the given episodes, from the streaming numpy classifier."""
    keep = {int(i) for i in ids}
    fingers = ds.episode_finger()
    A = ds.arrays
    out: dict[int, tuple[FloatArray, np.ndarray]] = {}
    from qpfinger.types import TactileFrame

    for eid, sl in ds.episode_slices().items():
        if eid not in keep:
            continue
        clf = StabilityClassifier(model, fingers[eid])
        counts = A["counts"][sl].astype(float)
        ts = A["timestamp"][sl]
        rs = A["received"][sl]
        n = counts.shape[0]
        p = np.zeros(n)
        y = np.zeros(n, dtype=np.int8)
        for i in range(n):
            s = clf.update(
                TactileFrame(float(ts[i]), fingers[eid], counts[i], float(rs[i])), float(rs[i])
            )
            p[i], y[i] = s.p, s.y
        out[eid] = (p, y)
    return out


def _frame_scores(labels: np.ndarray, p: FloatArray, y: np.ndarray) -> dict[str, float]:
    from sklearn.metrics import balanced_accuracy_score, roc_auc_score

    if labels.size == 0:
        return {
            "accuracy": math.nan,
            "balanced_accuracy": math.nan,
            "roc_auc": math.nan,
            "unstable_recall": math.nan,
            "stable_precision": math.nan,
            "stable_recall": math.nan,
        }
    acc = float(np.mean(y == labels))
    two = len(np.unique(labels)) == 2
    bal = float(balanced_accuracy_score(labels, y)) if two else math.nan
    auc = float(roc_auc_score(labels, p)) if two else math.nan
    unst = labels == 0
    rec0 = float(np.mean(y[unst] == 0)) if unst.any() else math.nan
    pos = y == 1
    prec1 = float(np.mean(labels[pos] == 1)) if pos.any() else math.nan
    st = labels == 1
    rec1 = float(np.mean(y[st] == 1)) if st.any() else math.nan
    return {
        "accuracy": acc,
        "balanced_accuracy": bal,
        "roc_auc": auc,
        "unstable_recall": rec0,
        "stable_precision": prec1,
        "stable_recall": rec1,
    }


def onset_latencies(
    ds: StabilityDataset, outputs: dict[int, tuple[FloatArray, np.ndarray]]
) -> tuple[list[float], int, list[str]]:
    """Detection latencies [s] of the ground-truth onsets, the number missed, and their kinds."""
    A = ds.arrays
    sls = ds.episode_slices()
    lat: list[float] = []
    kinds: list[str] = []
    missed = 0
    for e, t_on, kind in zip(A["onset_episode"], A["onset_time"], A["onset_kind"], strict=True):
        eid = int(e)
        if eid not in outputs:
            continue
        sl = sls[eid]
        ts = A["timestamp"][sl]
        rs = A["received"][sl]
        lab = A["label"][sl]
        _, y = outputs[eid]
        after = np.flatnonzero(ts >= t_on - 1e-9)
        found = None
        for i in after:
            if y[i] == 0:
                found = i
                break
            if lab[i] == 1 and ts[i] > t_on + 0.03:  # stable again: the event is over
                break
        if found is None:
            missed += 1
            continue
        lat.append(float(rs[found] - t_on))
        kinds.append("slip" if int(kind) == 0 else "loss")
    return lat, missed, kinds


def evaluate_model(
    model: StabilityModel, ds: StabilityDataset, test_ids: list[int], heldout_ids: list[int]
) -> dict[str, Any]:
    """Scores of the streaming classifier on test episodes and held-out objects/frictions."""
    out: dict[str, Any] = {}
    outputs = run_classifier(model, ds, set(test_ids) | set(heldout_ids))
    sls = ds.episode_slices()
    A = ds.arrays

    def gather(ids: list[int]) -> tuple[np.ndarray, FloatArray, np.ndarray]:
        labs, ps, ys = [np.zeros(0, dtype=np.int8)], [np.zeros(0)], [np.zeros(0, dtype=np.int8)]
        for eid in ids:
            lab = A["label"][sls[eid]]
            m = lab >= 0
            p, y = outputs[eid]
            labs.append(lab[m])
            ps.append(p[m])
            ys.append(y[m])
        return np.concatenate(labs).astype(int), np.concatenate(ps), np.concatenate(ys)

    lab_t, p_t, y_t = gather(test_ids)
    out.update(_frame_scores(lab_t, p_t, y_t))
    lab_h, p_h, y_h = gather(heldout_ids)
    sh = _frame_scores(lab_h, p_h, y_h)
    out["heldout_object_accuracy"] = sh["accuracy"]
    out["heldout_object_balanced_accuracy"] = sh["balanced_accuracy"]
    lat, missed, kinds = onset_latencies(ds, {e: outputs[e] for e in test_ids})
    lat_ms = np.array(lat) * 1e3
    out["latency_ms_median"] = float(np.median(lat_ms)) if lat_ms.size else math.nan
    out["latency_ms_p90"] = float(np.percentile(lat_ms, 90)) if lat_ms.size else math.nan
    for kind in ("slip", "loss"):
        sel = np.array([k == kind for k in kinds], dtype=bool)
        out[f"latency_ms_median_{kind}"] = float(np.median(lat_ms[sel])) if sel.any() else math.nan
    out["n_onsets"] = len(lat) + missed
    out["n_missed_onsets"] = missed
    out["n_test"] = int(lab_t.size)
    out["n_heldout"] = int(lab_h.size)
    return out


def train(ds: StabilityDataset, settings: TrainSettings | None = None) -> TrainResult:
    """Split by episode, fit, export and evaluate (see the module docstring)."""
    cfg = settings or TrainSettings()
    t0 = time.perf_counter()
    train_ids, test_ids, held = split_episodes(ds, cfg.test_size, cfg.seed)
    X, y, _ = dataset_features(ds, train_ids, cfg.features)
    pipe = fit_pipeline(X, y, cfg)
    gen = ds.metadata.get("generator", {})
    meta = {
        "versions": versions(),
        "training": {
            "seed": cfg.seed,
            "test_size": cfg.test_size,
            "C": cfg.C,
            "class_weight": cfg.class_weight,
            "generator": gen,
            "n_episodes": len(ds.episodes),
            "train_episodes": len(train_ids),
            "test_episodes": len(test_ids),
            "heldout_episodes": len(held),
        },
    }
    period = 1.0 / float(gen.get("sensor_rate_hz", 150.0))
    model = model_from_pipeline(pipe, cfg.features, meta, sample_period=period)
    ev = evaluate_model(model, ds, test_ids, held)
    ev["n_train"] = int(y.size)
    ev["train_seconds"] = round(time.perf_counter() - t0, 2)
    model.metadata["evaluation"] = {k: v for k, v in ev.items() if k != "train_seconds"}
    return TrainResult(model, pipe, train_ids, test_ids, held, ev)


def evaluate_on(model: StabilityModel, ds: StabilityDataset) -> dict[str, Any]:
    """Scores of a model on a whole evaluation dataset: its held-out objects/frictions apart,
    every other episode as a test episode (``n_train`` from the model's metadata)."""
    held = sorted(ds.heldout_ids())
    rest = sorted(set(ds.episode_ids().tolist()) - set(held))
    ev = evaluate_model(model, ds, rest, held)
    ev["n_train"] = int(model.metadata.get("evaluation", {}).get("n_train", 0))
    return ev


def check_targets(ev: dict[str, Any]) -> list[str]:
    """The targets an evaluation misses, as readable lines (empty: all met)."""
    bad = []
    for key, (op, bound) in TARGETS.items():
        v = ev.get(key, math.nan)
        ok = v >= bound if op == ">=" else v <= bound
        if not (isinstance(v, float | int) and math.isfinite(v) and ok):
            bad.append(f"{key} = {v} (target {op} {bound})")
    return bad
