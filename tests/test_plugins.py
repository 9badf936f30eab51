"""A user's own block from the command line (qpfinger.control.plugins): a recipe's ``plugins``
key names a Python file beside it, and ``compare-controllers`` compares the recipe from a
folder outside the repository, its workers included; an installed package's entry point in
the ``qpfinger.blocks`` group; bad plugin entries are one line and exit 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BLOCKS = '''
"""A user's block module: docs/extending.md's tangential damping task."""
from typing import ClassVar

from qpfinger.control.qp import Scope, Task, register_block
from qpfinger.control.qp.chain import ContactLike


@register_block
class TangentialDamping(Task):
    name: ClassVar[str] = "tangential_damping"
    scope: ClassVar[Scope] = "contact"

    def __init__(self, contact: ContactLike, weight: float, kd: float = 20.0) -> None:
        super().__init__(2, weight)
        self.contact = contact
        self.kd = float(kd)

    def variables(self) -> tuple[str, ...]:
        return (self.contact.chain.qdd,)

    def compute(self) -> None:
        c = self.contact
        k = c.kinematics
        J, r = self.out
        J[:] = c.tangents.T @ k.J_v
        r[:] = -c.tangents.T @ (self.kd * (k.J_v @ k.v) + k.dJv_v)
'''

RECIPE = """controller = "qp"
extends = "qp_direction"
name = "qp_damped"
{plugins}
[tasks.tangential_damping]
weight = 1.0e3
kd = 20.0
"""

ONE = """
name = "one"
[[scenario]]
name = "one_index"
finger = "index"
duration = 1.0
seed = 5
object = { shape = "box", size = [0.02, 0.02, 0.01], friction = 0.8 }
approach = { q_contact = [0.0, 0.6, 0.6, 0.5] }
target = { frame = "normal", angle = 0.3 }
"""


def _cli(*args: str, cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
        cwd=cwd,
        env={**os.environ, "MPLBACKEND": "Agg", **(env or {})},
    )


@pytest.fixture
def user_folder(tmp_path: Path) -> Path:
    """A folder outside the repository with a block module, a suite and two recipes."""
    (tmp_path / "my_blocks.py").write_text(BLOCKS)
    (tmp_path / "qp_damped.toml").write_text(RECIPE.format(plugins='plugins = ["my_blocks.py"]'))
    (tmp_path / "no_plugin.toml").write_text(RECIPE.format(plugins=""))
    (tmp_path / "one.toml").write_text(ONE)
    return tmp_path


def test_a_users_block_module_runs_from_the_command_line(user_folder: Path) -> None:
    """Only the recipe names the module: no import by a script, no copy into the package;
    the episode runs in a worker process (``--jobs 2``) that imports it again."""
    r = _cli(
        "compare", "--suite", "one.toml", "--formulation", "qp_damped.toml", "--out", "run",
        "--jobs", "2", "--quiet", "--json", "m.json", cwd=user_folder,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    data = json.loads((user_folder / "m.json").read_text())
    (episode,) = data["episodes"]
    assert episode["formulation"] == "qp_damped" and episode["error"] is None
    assert episode["reached_direction_phase"] and episode["theta_meas_final_rad"] < 0.05
    manifest = json.loads((user_folder / "run" / "manifest.json").read_text())
    assert str(user_folder / "my_blocks.py") in json.dumps(manifest)  # hashed for --resume


def test_without_its_plugin_the_block_is_unknown_with_a_hint(user_folder: Path) -> None:
    r = _cli("compare", "--suite", "one.toml", "--formulation", "no_plugin.toml", cwd=user_folder)
    assert r.returncode == 2
    line = r.stderr.strip()
    assert "\n" not in line and "unknown task 'tangential_damping'" in line and "plugins" in line


@pytest.mark.parametrize(
    ("plugins", "message"),
    [
        ('plugins = ["missing.py"]', "plugin file"),
        ('plugins = ["not a module"]', "neither a Python file"),
        ('plugins = "my_blocks.py"', "must be a list"),
        ('plugins = ["no_such_module_xyz"]', "No module named 'no_such_module_xyz'"),
        ('plugins = ["broken.py"]', "failed on import: ZeroDivisionError"),
    ],
)
def test_bad_plugins_are_one_line_and_exit_2(user_folder: Path, plugins: str, message: str) -> None:
    (user_folder / "broken.py").write_text("1 / 0\n")
    (user_folder / "bad.toml").write_text(RECIPE.format(plugins=plugins))
    r = _cli("compare", "--suite", "one.toml", "--formulation", "bad.toml", cwd=user_folder)
    assert r.returncode == 2, r.stderr
    assert "\n" not in r.stderr.strip() and message in r.stderr, r.stderr


def test_an_installed_packages_entry_point_registers_its_block(user_folder: Path) -> None:
    """A distribution on the path whose metadata declares the block in ``qpfinger.blocks``:
    a recipe names the block alone, without ``plugins``."""
    site = user_folder / "site"
    (site / "userblocks").mkdir(parents=True)
    (site / "userblocks" / "__init__.py").write_text(BLOCKS.replace("@register_block\n", ""))
    info = site / "userblocks-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: userblocks\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(
        "[qpfinger.blocks]\ntangential_damping = userblocks:TangentialDamping\n"
    )
    code = (
        "from qpfinger.control import build_controller\n"
        "c = build_controller('no_plugin.toml')\n"
        "print(type(c.contact.block('tangential_damping')).__module__)\n"
    )
    path = os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
        cwd=user_folder,
        env={**os.environ, "PYTHONPATH": path},
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "userblocks"
