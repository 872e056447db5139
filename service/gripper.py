"""The parallel-jaw gripper a request plans for: the robot's, so it comes with the request (`options.gripper`),
never from the model's manifest.

Its geometry decides what a grasp needs around it: the pads reach `jaw_reach_m` below the surface at the centre
(Algorithm 1's descent), a pad goes down into gaps at least `pad_gap_m` wide, the hand opens to the chord plus
`opening_margin_m` before it closes, and each finger, `finger_thickness_m` along the closing line and
`pad_width_m` across it, must find that space free of other relief; a pad holds a face only within its friction
cone (`friction`), the antipodal condition. The simulation harness plans with the same
presets, so labels, trials and serving share one set of numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace


@dataclass(frozen=True)
class Gripper:
    name: str
    max_opening_m: float  # the widest the fingers open
    jaw_reach_m: float = 0.025
    pad_gap_m: float = 0.01
    pad_width_m: float = 0.02
    finger_thickness_m: float = 0.01
    opening_margin_m: float = 0.02  # opened to width + this (so each finger clears the contact by half of it)
    # pad-object friction coefficient (rubber pads on plastic, wood, card: 0.6 to 1); faces more oblique to the
    # closing line than atan(friction) slip (`oblique`)
    friction: float = 0.8

    @property
    def max_width_m(self) -> float:
        """The widest chord it can grasp: its opening less the margin it opens by."""
        return self.max_opening_m - self.opening_margin_m


# Franka Emika's hand (80 mm stroke, 20 mm fingertips) and Robotiq's 2F-85 (85 mm stroke, 22 mm pads)
PRESETS: dict[str, Gripper] = {
    "panda": Gripper("panda", max_opening_m=0.08),
    "robotiq_2f85": Gripper("robotiq_2f85", max_opening_m=0.085, pad_width_m=0.022, finger_thickness_m=0.009),
}
PANDA = PRESETS["panda"]  # the simulation harness's robots carry this hand
DEFAULT = PANDA
OVERRIDABLE = tuple(f.name for f in fields(Gripper) if f.name != "name")


def gripper(preset: str = "panda", **overrides: float | None) -> Gripper:
    """A preset with any of its figures replaced (None keeps the preset's)."""
    chosen = {k: v for k, v in overrides.items() if v is not None}
    return replace(PRESETS[preset], **chosen) if chosen else PRESETS[preset]
