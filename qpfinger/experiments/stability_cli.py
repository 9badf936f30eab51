"""``qpfinger stability generate | train | evaluate``: the classifier's command-line tools.

* ``generate``: simulate episodes into a dataset (``--out data.npz``, plus ``data.json``).
* ``train``: fit on one or more datasets and write a model file; ``--rebuild-default``
  regenerates, with the fixed seeds of :data:`DEFAULT_RECIPE`, the training data, the bundled
  model and the bundled evaluation set (one command).
* ``evaluate [--json]``: score a model (default: the bundled one) on a dataset (default: the
  bundled evaluation set).

Handlers take the parsed ``args`` and return an exit code; errors are qpfinger exceptions.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError
from qpfinger.resources import output_dir, output_file
from qpfinger.stability.classifier import DEFAULT_MODEL_PATH

MODELS_DIR = DEFAULT_MODEL_PATH.parent
DEFAULT_EVAL_SET = MODELS_DIR / "eval_small.npz"
"""The bundled small evaluation set (npz + json)."""

DEFAULT_RECIPE: dict[str, Any] = {
    "train_episodes": 600,
    "train_seed": 20240601,
    "eval_episodes": 100,
    "eval_seed": 777,
    "split_seed": 0,
    "class_weight": None,
}
"""Seeds and sizes of the bundled model and evaluation set (``train --rebuild-default``)."""


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _class_weight(text: str) -> str | float | None:
    if text in ("none", "balanced"):
        return None if text == "none" else text
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be none, balanced or a number, got {text!r}"
        ) from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``stability generate|train|evaluate`` to the ``qpfinger`` parser."""
    p = subparsers.add_parser(
        "stability", help="contact-stability classifier: data, training, evaluation"
    )
    sub = p.add_subparsers(dest="stability_command", required=True, metavar="STEP")

    g = sub.add_parser("generate", help="simulate labelled tactile episodes (MuJoCo)")
    g.add_argument("--out", required=True, help="dataset path (.npz; a .json is written beside)")
    g.add_argument("--episodes", type=_positive_int, default=400)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--jobs", type=int, default=-1, help="joblib workers (-1: all cores)")
    g.add_argument("--first-id", type=int, default=0, help="id of the first episode")
    g.set_defaults(handler=cmd_generate)

    t = sub.add_parser("train", help="fit the logistic regression and write a model file")
    t.add_argument("--data", nargs="+", help="dataset(s) written by `stability generate`")
    t.add_argument("--out", help="model file to write (.json)")
    t.add_argument("--seed", type=int, default=0, help="seed of the episode split")
    t.add_argument("--test-size", type=float, default=0.25)
    t.add_argument("--C", type=float, default=1.0, help="inverse regularisation strength")
    t.add_argument("--window", type=int, default=8, help="frames per feature window")
    t.add_argument(
        "--class-weight",
        type=_class_weight,
        default=None,
        help="class weights of the fit (none: every frame weighs the same; balanced: both "
        "classes weigh the same; a number w: each unstable frame weighs w, a stable one 1)",
    )
    t.add_argument("--json", action="store_true", help="print the evaluation as one JSON object")
    t.add_argument(
        "--rebuild-default",
        action="store_true",
        help="regenerate the bundled model and evaluation set (fixed seeds)",
    )
    t.add_argument("--jobs", type=int, default=-1, help="joblib workers for --rebuild-default")
    t.add_argument("--keep-data", help="with --rebuild-default: also save the training set here")
    t.set_defaults(handler=cmd_train)

    e = sub.add_parser("evaluate", help="score a model on a dataset")
    e.add_argument("--model", help="model file (default: the bundled model)")
    e.add_argument("--data", help="dataset (default: the bundled evaluation set)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(handler=cmd_evaluate)


def _load_many(paths: list[str]) -> Any:
    from qpfinger.stability.dataset import StabilityDataset, merge

    sets = [StabilityDataset.load(p) for p in paths]
    return sets[0] if len(sets) == 1 else merge(sets)


def _print_eval(ev: dict[str, Any], as_json: bool, title: str) -> None:
    from qpfinger.stability.training import EVALUATION_KEYS, check_targets

    if as_json:
        print(json.dumps({k: _clean(v) for k, v in ev.items()}))
        return
    print(title)
    for k in (*EVALUATION_KEYS, *(k for k in ev if k not in EVALUATION_KEYS)):
        if k in ev:
            v = ev[k]
            print(f"  {k:<34} {v:.4f}" if isinstance(v, float) else f"  {k:<34} {v}")
    missed = check_targets(ev)
    print("  targets: " + ("all met" if not missed else "MISSED: " + "; ".join(missed)))


def _clean(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def cmd_generate(args: argparse.Namespace) -> int:
    """``stability generate``."""
    from qpfinger.simulation.stability_episodes import generate_dataset
    from qpfinger.stability.dataset import GeneratorSettings, StabilityDataset

    StabilityDataset.check_output(args.out, "--out")
    cfg = GeneratorSettings(n_episodes=args.episodes, seed=args.seed)
    ds = generate_dataset(cfg, n_jobs=args.jobs, first_id=args.first_id)
    path = ds.save(args.out)
    labels = ds.arrays["label"]
    print(
        f"wrote {path} ({len(ds.episodes)} episodes, {ds.n_frames} frames: "
        f"{int((labels == 1).sum())} stable, {int((labels == 0).sum())} unstable, "
        f"{int((labels < 0).sum())} unlabelled)",
        file=sys.stderr,
    )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    """``stability train``."""
    from qpfinger.stability.dataset import StabilityDataset
    from qpfinger.stability.features import FeatureSettings
    from qpfinger.stability.training import TrainSettings, train

    if args.rebuild_default:
        keep = Path(args.keep_data) if args.keep_data else None
        if keep is not None:
            StabilityDataset.check_output(keep, "--keep-data")
        ev = rebuild_default(n_jobs=args.jobs, keep_training_data=keep)
        _print_eval(ev, args.json, f"bundled model rebuilt: {MODELS_DIR / 'default.json'}")
        return 0
    if not args.data or not args.out:
        raise ConfigError("stability train needs --data and --out (or --rebuild-default)")
    output_file(args.out, "--out")
    ds = _load_many(args.data)
    res = train(
        ds,
        TrainSettings(
            seed=args.seed,
            test_size=args.test_size,
            C=args.C,
            class_weight=args.class_weight,
            features=FeatureSettings(window=args.window),
        ),
    )
    res.model.save(args.out)
    _print_eval(res.evaluation, args.json, f"model written to {args.out}; held-out episodes:")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """``stability evaluate``."""
    from qpfinger.stability.classifier import StabilityModel
    from qpfinger.stability.dataset import StabilityDataset
    from qpfinger.stability.training import evaluate_on

    model = StabilityModel.load(args.model)
    ds = StabilityDataset.load(args.data if args.data else DEFAULT_EVAL_SET)
    ev = evaluate_on(model, ds)
    _print_eval(
        ev,
        args.json,
        f"model {args.model or 'bundled'} on {args.data or 'the bundled evaluation set'}:",
    )
    return 0


def rebuild_default(
    n_jobs: int = -1, out_dir: Path | None = None, keep_training_data: Path | None = None
) -> dict[str, Any]:
    """Regenerate the bundled model and evaluation set with the seeds of
    :data:`DEFAULT_RECIPE`; return the evaluation on the evaluation set.

    Args:
        n_jobs: joblib workers.
        out_dir: where to write ``default.json`` and ``eval_small.npz`` (default: the package's
            ``stability/models``).
        keep_training_data: also save the training dataset there (it is not bundled).
    """
    from qpfinger.simulation.stability_episodes import generate_dataset
    from qpfinger.stability.dataset import GeneratorSettings
    from qpfinger.stability.training import TrainSettings, evaluate_on, train

    r = DEFAULT_RECIPE
    out = output_dir(out_dir or MODELS_DIR, "model folder")
    data = generate_dataset(
        GeneratorSettings(n_episodes=r["train_episodes"], seed=r["train_seed"]), n_jobs=n_jobs
    )
    if keep_training_data is not None:
        data.save(keep_training_data)
    res = train(data, TrainSettings(seed=r["split_seed"], class_weight=r["class_weight"]))
    evset = generate_dataset(
        GeneratorSettings(n_episodes=r["eval_episodes"], seed=r["eval_seed"]),
        n_jobs=n_jobs,
        first_id=100000,
    )
    evset.save(out / "eval_small.npz")
    ev = evaluate_on(res.model, evset)
    res.model.metadata["recipe"] = dict(r)
    res.model.metadata["evaluation_small"] = {k: _clean(v) for k, v in ev.items()}
    res.model.metadata["evaluation"] = {
        k: _clean(v) for k, v in res.model.metadata["evaluation"].items()
    }
    res.model.save(out / "default.json")
    return ev
