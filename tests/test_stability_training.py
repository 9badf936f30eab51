"""Dataset generation, labels, training and evaluation of the stability classifier; the bundled
model's figures on the committed evaluation set; the ``qpfinger stability`` commands."""

from __future__ import annotations

import argparse
import json
import math
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from qpfinger.exceptions import ConfigError, DataFileError, UnknownNameError
from qpfinger.experiments.stability_cli import DEFAULT_EVAL_SET, register
from qpfinger.simulation.stability_episodes import generate_dataset, simulate_episode
from qpfinger.stability import StabilityModel
from qpfinger.stability.dataset import (
    GeneratorSettings,
    StabilityDataset,
    draw_episode,
    episode_seeds,
    find_onsets,
    merge,
    step_labels,
)
from qpfinger.stability.training import (
    EVALUATION_KEYS,
    TARGETS,
    TrainSettings,
    check_targets,
    evaluate_on,
    train,
)

SMALL = GeneratorSettings(n_episodes=64, seed=4242)
"""The small set the retraining test generates (about 25 s on 2 cores)."""

RETRAIN_ACCURACY_BOUND = 0.95
"""Accuracy that retraining on the SMALL set must reach on its held-out episodes (split seed
0, 30 % of the episodes: it scores 0.984; 0.967-0.985 over three split seeds). It is below
the project's 98 % target: with a dozen test episodes the figure depends on which episodes
are drawn, and one slow, lightly loaded slide after a friction drop, missed for its whole
duration, moves it by a point (see ``test_bundled_model_meets_the_targets``)."""


@pytest.fixture(scope="module")
def small() -> StabilityDataset:
    return generate_dataset(SMALL, n_jobs=2)


# -- labels -------------------------------------------------------------------------------
def test_step_labels_follow_the_definitions() -> None:
    fn = np.array([0.0, 0.01, 0.2, 0.3, 0.3, 0.3, 0.0, 0.3, 0.3])
    vs = np.array([0.0, 0.0, 0.0, 0.0005, 0.002, 0.0, 0.0, 0.0, 0.0])
    cov = np.array([1, 1, 1, 1, 1, 1, 1, 0.2, 1.0])
    lab = step_labels(fn, vs, 0.05, 1e-3, cov, 0.5)
    # before contact: unlabelled; creep below 1 mm/s: stable; slip: unstable; loss after
    # contact: unstable; a contact off the taxels: unlabelled
    assert lab.tolist() == [-1, -1, 1, 1, 0, 1, 0, -1, 1]


def test_onsets_need_a_stable_run_then_an_unstable_run() -> None:
    dt = 0.001
    lab = np.array([-1] * 10 + [1] * 40 + [0] * 40 + [1] * 10 + [0] * 5 + [1] * 50, dtype=np.int8)
    contact = np.ones(lab.size, dtype=bool)
    contact[50:90] = False
    t, k = find_onsets(lab, contact, dt, 0.03, 0.03)
    assert t.tolist() == pytest.approx([0.05])  # the 5-step blip is not an onset
    assert k.tolist() == [1]  # contact lost


# -- generation ---------------------------------------------------------------------------
def test_episodes_are_reproducible_from_their_seed() -> None:
    cfg = GeneratorSettings(n_episodes=3, seed=9)
    seeds = episode_seeds(cfg)
    assert seeds == episode_seeds(cfg)
    spec = draw_episode(cfg, 0, seeds[0])
    a = simulate_episode(spec, cfg)
    b = simulate_episode(spec, cfg)
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_array_equal(a.label, b.label)
    assert a.timestamp.size > 100
    np.testing.assert_allclose(np.diff(a.timestamp), 1 / 150, atol=1.5e-3)  # 1 kHz grid
    np.testing.assert_allclose(a.received - a.timestamp, 0.005, atol=1e-9)


def test_small_set_covers_the_ground(small: StabilityDataset) -> None:
    eps = small.episodes
    assert len(eps) == SMALL.n_episodes
    assert {e["finger"] for e in eps} == {"index", "middle", "ring", "thumb"}
    assert {"box", "cylinder", "sphere"} <= {e["shape"] for e in eps}
    assert all(0.3 <= e["friction"] <= 1.2 for e in eps)
    assert any(e["heldout"] for e in eps) and not all(e["heldout"] for e in eps)
    assert len({e["noise_std"] for e in eps}) >= 2
    lab = small.arrays["label"]
    assert (lab == 1).sum() > 0.4 * lab.size and (lab == 0).sum() > 0.15 * lab.size
    # no frame before the first contact is labelled
    for e in eps:
        sl = small.episode_slices()[e["id"]]
        ts, lb = small.arrays["timestamp"][sl], lab[sl]
        if e["first_contact"] is not None:
            assert np.all(lb[ts < e["first_contact"] - 1e-9] == -1)
    assert small.arrays["onset_time"].size >= 10


def test_dataset_files_round_trip(small: StabilityDataset, tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        p = small.save(tmp_path / "set")
    finally:
        os.umask(old)
    assert p.suffix == ".npz" and p.with_suffix(".json").is_file()
    for f in (p, p.with_suffix(".json")):
        assert stat.S_IMODE(f.stat().st_mode) == 0o644, f
    back = StabilityDataset.load(p)
    np.testing.assert_array_equal(back.arrays["counts"], small.arrays["counts"])
    assert back.metadata == json.loads(p.with_suffix(".json").read_text())
    assert back.metadata["generator"] == SMALL.to_json()
    assert GeneratorSettings.from_json(back.metadata["generator"]) == SMALL
    with pytest.raises(ConfigError, match="share episode ids"):
        merge([back, back])
    with pytest.raises(DataFileError, match="does not exist"):
        StabilityDataset.load(tmp_path / "nothing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(DataFileError, match="lacks the arrays"):
        StabilityDataset.load(tmp_path / "other.npz")


def test_bad_generator_settings() -> None:
    with pytest.raises(UnknownNameError, match="index, middle, ring, thumb"):
        GeneratorSettings(fingers=("pinky",))
    with pytest.raises(UnknownNameError, match="box, cylinder, sphere, capsule"):
        GeneratorSettings(shapes=("cone",))
    with pytest.raises(ConfigError, match="friction_range"):
        GeneratorSettings(friction_range=(0.0, 1.0))
    with pytest.raises(ConfigError, match="event_weights"):
        GeneratorSettings(event_weights=(1.0, 1.0))
    with pytest.raises(ConfigError, match="unknown generator settings"):
        GeneratorSettings.from_json({"colour": 1})


# -- training ---------------------------------------------------------------------------
def test_class_weights() -> None:
    assert TrainSettings().sklearn_class_weight() is None
    assert TrainSettings(class_weight="balanced").sklearn_class_weight() == "balanced"
    assert TrainSettings(class_weight=1.5).sklearn_class_weight() == {0: 1.5, 1: 1.0}
    for bad in (0.0, -1.0, float("nan"), "heavy", True):
        with pytest.raises(ConfigError, match="class_weight"):
            TrainSettings(class_weight=bad)  # type: ignore[arg-type]
    parser = _parser()
    for text, want in (("none", None), ("balanced", "balanced"), ("1.5", 1.5)):
        args = parser.parse_args(["stability", "train", "--class-weight", text])
        assert args.class_weight == want
    with pytest.raises(SystemExit):
        parser.parse_args(["stability", "train", "--class-weight", "0"])


def test_retraining_on_a_small_set(small: StabilityDataset) -> None:
    res = train(small, TrainSettings(seed=0, test_size=0.3))
    ev = res.evaluation
    assert set(EVALUATION_KEYS) <= set(ev)
    assert not set(res.train_ids) & set(res.test_ids)  # split by episode
    held = small.heldout_ids()
    assert not held & set(res.train_ids) and not held & set(res.test_ids)
    assert ev["n_train"] > ev["n_test"] > 0
    assert ev["accuracy"] >= RETRAIN_ACCURACY_BOUND
    assert ev["balanced_accuracy"] >= RETRAIN_ACCURACY_BOUND
    assert ev["roc_auc"] >= 0.99
    assert ev["heldout_object_accuracy"] >= RETRAIN_ACCURACY_BOUND
    assert math.isfinite(ev["latency_ms_median"]) and ev["latency_ms_median"] <= 20.0
    # the exported model reproduces the pipeline's probabilities
    from qpfinger.stability.training import dataset_features

    X, _, _ = dataset_features(small, res.test_ids, res.model.features)
    np.testing.assert_allclose(
        res.model.probability(X), res.pipeline.predict_proba(X)[:, 1], atol=1e-9, rtol=0
    )


# -- the bundled model ------------------------------------------------------------------
@pytest.fixture(scope="module")
def bundled() -> tuple[StabilityModel, dict]:
    model = StabilityModel.load()
    return model, evaluate_on(model, StabilityDataset.load(DEFAULT_EVAL_SET))


def test_committed_evaluation_set_is_small() -> None:
    assert DEFAULT_EVAL_SET.stat().st_size < 2_000_000
    ds = StabilityDataset.load(DEFAULT_EVAL_SET)
    model = StabilityModel.load()
    # the evaluation set was generated apart from the training data
    assert ds.metadata["generator"]["seed"] != model.metadata["training"]["generator"]["seed"]


def test_bundled_model_figures_on_the_committed_evaluation_set(bundled) -> None:
    """The figures are those recorded when the model was built (``evaluation_small`` in the
    model file), computed again by the streaming numpy classifier."""
    model, ev = bundled
    recorded = model.metadata["evaluation_small"]
    for k in (*EVALUATION_KEYS, "stable_precision", "stable_recall", "n_missed_onsets"):
        assert ev[k] == pytest.approx(recorded[k], abs=1e-9), k
    # floors just under the figures of the model before the silicone's non-linearity and the
    # 0.2-3 N holds (accuracy 0.976, balanced 0.973, held-out objects 0.982, AUC 0.997,
    # unstable recall 0.961, stable recall 0.985, latency 9 ms): a retrained model must not be
    # worse.
    assert ev["roc_auc"] >= 0.995
    assert ev["unstable_recall"] >= 0.95  # missed slip or loss: <= 5 % of the unstable frames
    assert ev["stable_recall"] >= 0.975  # false "unstable" during stable pressing: <= 2.5 %
    assert ev["latency_ms_median"] <= 20.0


def test_bundled_model_keeps_the_accuracy_floors(bundled) -> None:
    _, ev = bundled
    assert ev["accuracy"] >= 0.975
    assert ev["balanced_accuracy"] >= 0.97
    assert ev["heldout_object_accuracy"] >= 0.975


def test_bundled_model_meets_the_targets(bundled) -> None:
    """On the evaluation set of the non-linear sensor with the sticking contact (no creep near
    the 1 mm/s label threshold) and 0.2-3 N holds: accuracy 98.3 %, balanced 97.9 %,
    held-out objects 98.6 %, 8 ms."""
    _, ev = bundled
    assert check_targets(ev) == [], TARGETS


# -- command line -----------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="qpfinger")
    register(parser.add_subparsers(dest="command", required=True))
    return parser


def test_cli_evaluate_json(capsys: pytest.CaptureFixture[str]) -> None:
    args = _parser().parse_args(["stability", "evaluate", "--json"])
    assert args.handler(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(EVALUATION_KEYS) <= set(out)


def test_cli_generate_train_evaluate(
    small: StabilityDataset, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = _parser()
    data = small.save(tmp_path / "small.npz")
    model = tmp_path / "model.json"
    args = parser.parse_args(
        ["stability", "train", "--data", str(data), "--out", str(model), "--json"]
    )
    assert args.handler(args) == 0
    assert set(EVALUATION_KEYS) <= set(json.loads(capsys.readouterr().out))
    args = parser.parse_args(["stability", "evaluate", "--model", str(model), "--data", str(data)])
    assert args.handler(args) == 0
    assert "accuracy" in capsys.readouterr().out
    args = parser.parse_args(
        [
            "stability",
            "generate",
            "--out",
            str(tmp_path / "g"),
            "--episodes",
            "1",
            "--jobs",
            "1",
            "--seed",
            "3",
        ]
    )
    assert args.handler(args) == 0
    assert StabilityDataset.load(tmp_path / "g.npz").episodes[0]["id"] == 0
    args = parser.parse_args(["stability", "train", "--data", str(data)])
    with pytest.raises(ConfigError, match="--out"):
        args.handler(args)


def test_committed_evaluation_set_is_reproducible_from_its_seeds() -> None:
    """An episode of the committed evaluation set, simulated again from its seed, gives the
    same frames and labels (the set and the bundled model are regenerated by
    ``qpfinger stability train --rebuild-default`` when the generator changes)."""
    ds = StabilityDataset.load(DEFAULT_EVAL_SET)
    cfg = GeneratorSettings.from_json(ds.metadata["generator"])
    rec = ds.episodes[0]
    again = simulate_episode(draw_episode(cfg, rec["id"], rec["seed"]), cfg)
    sl = ds.episode_slices()[rec["id"]]
    np.testing.assert_array_equal(again.counts.astype(np.float32), ds.arrays["counts"][sl])
    np.testing.assert_array_equal(again.label, ds.arrays["label"][sl])
