"""Build hook: ship the data folders ``formulations/``, ``sim/`` and ``urdf/`` inside the wheel.

They live at the top of the repository (the project's fixed layout) and are copied to
``qpfinger/data/<folder>`` in the built package, where :mod:`qpfinger.resources` finds them.
An editable install or a source checkout reads them in place.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

DATA_FOLDERS = ("formulations", "sim", "urdf")
IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc", ".*")


class BuildWithData(build_py):
    """``build_py`` that also copies the top-level data folders into the package."""

    def run(self) -> None:
        super().run()
        root = Path(__file__).resolve().parent
        for folder in DATA_FOLDERS:
            target = Path(self.build_lib) / "qpfinger" / "data" / folder
            if target.exists():
                shutil.rmtree(target)
            shutil.copytree(root / folder, target, ignore=IGNORED)


setup(cmdclass={"build_py": BuildWithData})
