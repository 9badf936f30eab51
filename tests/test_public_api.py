"""The flat public namespace of ``qpfinger``: lazy names, ``__all__``, ``__dir__``,
``__version__``, and an ``import qpfinger`` that loads no heavy library."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from importlib import metadata

import pytest

import qpfinger

HEAVY = ("mujoco", "pinocchio", "numba", "matplotlib", "sklearn", "proxsuite", "numpy")


def test_import_qpfinger_loads_no_heavy_module() -> None:
    code = (
        "import json, sys; import qpfinger; "
        f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert json.loads(out.stdout) == []


def test_version_is_the_package_metadata() -> None:
    assert qpfinger.__version__ == metadata.version("qpfinger")


@pytest.mark.parametrize(
    ("name", "module"),
    [
        ("load_suite", "qpfinger.scenario"),
        ("build_controller", "qpfinger.control.factory"),
        ("run_episode", "qpfinger.simulation.runner"),
        ("episode_metrics", "qpfinger.experiments.metrics"),
        ("paper_figure", "qpfinger.experiments.plots"),
        ("EpisodeLog", "qpfinger.simulation.episode_log"),
        ("QPFingerError", "qpfinger.exceptions"),
        ("ConfigError", "qpfinger.exceptions"),
        ("OutputPathError", "qpfinger.exceptions"),
    ],
)
def test_flat_names_are_the_library_objects(name: str, module: str) -> None:
    assert getattr(qpfinger, name) is getattr(importlib.import_module(module), name)


def test_all_and_dir_list_every_public_name() -> None:
    for name in qpfinger.__all__:
        assert getattr(qpfinger, name) is not None, name
        assert name in dir(qpfinger), name
    exceptions = importlib.import_module("qpfinger.exceptions")
    for name in dir(exceptions):
        obj = getattr(exceptions, name)
        if isinstance(obj, type) and issubclass(obj, exceptions.QPFingerError):
            assert name in qpfinger.__all__, name


def test_unknown_name_lists_the_public_ones() -> None:
    with pytest.raises(AttributeError, match=r"no attribute 'runepisode'.*run_episode"):
        _ = qpfinger.runepisode  # type: ignore[attr-defined]


def test_readme_example_runs_through_the_flat_api(tmp_path: object) -> None:
    """A short episode through the names README's example uses."""
    from pathlib import Path

    suite = qpfinger.load_suite("regression.toml")
    scenario = suite.get("reg_index_flat_pad").model_copy(update={"duration": 0.6})
    log = qpfinger.run_episode(scenario, qpfinger.build_controller("qp_direction.toml"))
    m = qpfinger.episode_metrics(log)
    assert m.scenario == "reg_index_flat_pad" and m.nonfinite_commands == 0
    out = Path(str(tmp_path))
    assert qpfinger.paper_figure(log, out / "f.png").is_file()
    again = qpfinger.EpisodeLog.load(log.save(out / "log.npz"))
    assert again.n == log.n


def test_dir_lists_the_public_names_only() -> None:
    names = dir(qpfinger)
    assert names == sorted(qpfinger.__all__)
    assert not {"Any", "annotations", "importlib"} & set(names)
