"""The hand description: the URDF plus what qpfinger needs beyond it (one TOML file).

The TOML (``urdf/allegro_right_xela.toml`` by default) names the URDF, the taxel layout, the
armature of the joints and, per finger, its four joints, its tip frame and its fingertip
collision capsule. Both the pinocchio model (:class:`~qpfinger.hand.HandModel`) and the MuJoCo
world read this one description, so that they cannot drift apart.
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpfinger.exceptions import ConfigError, DataFileError, UnknownNameError
from qpfinger.resources import data_path
from qpfinger.types import FINGERS

DEFAULT_HAND = "allegro_right_xela.toml"


@functools.lru_cache(maxsize=1)
def finger_joints() -> int:
    """Joints of one finger of the bundled hand (every finger of the Allegro has the same)."""
    return len(HandDescription.load().fingers[FINGERS[0]].joints)


@dataclass(frozen=True)
class FingerDescription:
    """One finger: its joints (proximal to distal), tip frame and fingertip capsule in {E}.

    Attributes:
        name: one of :data:`qpfinger.types.FINGERS`.
        joints: the four joint names.
        tip_frame: URDF link name of the fingertip frame {E}.
        tip_radius: capsule radius [m].
        tip_half_length: half-length of the capsule's cylinder [m].
        tip_centre_z: capsule centre along z of {E} [m]; the axis is z of {E}.
    """

    name: str
    joints: tuple[str, ...]
    tip_frame: str
    tip_radius: float
    tip_half_length: float
    tip_centre_z: float


@dataclass(frozen=True)
class HandDescription:
    """A hand: URDF path, taxel layout path, armature [kg m^2] and the fingers."""

    name: str
    urdf_path: Path
    taxel_layout_path: Path
    armature: float
    fingers: dict[str, FingerDescription]

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The 16 joints in the project's order (index, middle, ring, thumb)."""
        return tuple(j for f in FINGERS for j in self.fingers[f].joints)

    def finger(self, name: str) -> FingerDescription:
        """Return one finger's description; unknown names raise :class:`UnknownNameError`."""
        if name not in self.fingers:
            raise UnknownNameError("finger", name, self.fingers)
        return self.fingers[name]

    def finger_slice(self, name: str) -> slice:
        """Slice of the finger's 4 joints in the project's 16-joint vectors."""
        i = FINGERS.index(self.finger(name).name)
        return slice(4 * i, 4 * i + 4)

    @classmethod
    def load(cls, path: str | Path | None = None) -> HandDescription:
        """Load a hand description TOML (default: the bundled Allegro + Xela hand).

        Raises:
            DataFileError: the file or the URDF it names does not exist.
            ConfigError: the TOML is malformed or misses a field.
        """
        toml_path = data_path("urdf", DEFAULT_HAND) if path is None else Path(path)
        if not toml_path.is_file():
            raise DataFileError(f"hand description {toml_path} does not exist")
        try:
            raw: dict[str, Any] = tomllib.loads(toml_path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"hand description {toml_path} is not valid TOML: {exc}") from exc
        base = toml_path.parent
        try:
            urdf = base / raw["urdf"]
            taxels = base / raw.get("taxel_layout", "xela_fingertip_taxels.csv")
            fingers_raw = raw["fingers"]
            fingers = {}
            for name in FINGERS:
                if name not in fingers_raw:
                    raise ConfigError(
                        f"hand description {toml_path} lacks [fingers.{name}]; "
                        f"it needs all of {', '.join(FINGERS)}"
                    )
                fr = fingers_raw[name]
                joints = tuple(fr["joints"])
                if len(joints) != 4:
                    raise ConfigError(f"finger {name} must list 4 joints, got {len(joints)}")
                fingers[name] = FingerDescription(
                    name=name,
                    joints=joints,
                    tip_frame=str(fr["tip_frame"]),
                    tip_radius=float(fr["tip_radius"]),
                    tip_half_length=float(fr["tip_half_length"]),
                    tip_centre_z=float(fr["tip_centre_z"]),
                )
            armature = float(raw.get("armature", 0.0))
        except KeyError as exc:
            raise ConfigError(f"hand description {toml_path} misses the field {exc}") from exc
        if not urdf.is_file():
            raise DataFileError(f"URDF {urdf} named by {toml_path} does not exist")
        return cls(str(raw.get("name", toml_path.stem)), urdf, taxels, armature, fingers)
