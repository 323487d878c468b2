"""The map's class colours are told apart by a deuteranope and a protanope.

Oracle: the colour-vision-deficiency simulation of Machado, Oliveira and
Fernandes (IEEE TVCG 2009; severity 1, matrices on linear sRGB), then the
CIE76 colour difference ΔE*ab in CIELAB (D65). Every pair of classes must
differ by at least MIN_DELTA_E = 20 after the simulation (twice the ~10 of
"clearly different at a glance" for flat patches: the map's cells are
small). The palette before this one is checked to fail it (its orange and
green classes are 16.7 apart for a protanope), so the test can fail. Not
required: a grey print (the new palette's light grey and sky blue are 6.1
apart in luminance).
"""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

from tests.conftest import REPO

APP_JS = REPO / "hsc_verify" / "explore" / "static" / "app.js"
MIN_DELTA_E = 20.0
#: Machado et al. 2009, severity 1.0.
DEUTERANOPIA = np.array([[0.367322, 0.860646, -0.227968],
                         [0.280085, 0.672501, 0.047413],
                         [-0.011820, 0.042940, 0.968881]])
PROTANOPIA = np.array([[0.152286, 1.052583, -0.204868],
                       [0.114503, 0.786281, 0.099216],
                       [-0.003882, -0.048116, 1.051998]])
OLD_PALETTE = ["#c4c8d0", "#d7301f", "#f4a259", "#2e9e5b", "#8fb8de"]


def _palette() -> list[str]:
    m = re.search(r"const CLASS_COLORS = \[([^\]]*)\]", APP_JS.read_text())
    assert m, "CLASS_COLORS not found in app.js"
    return re.findall(r'"(#[0-9a-fA-F]{6})"', m.group(1))


def _linear(hex_color: str) -> np.ndarray:
    c = np.array([int(hex_color[i:i + 2], 16) for i in (1, 3, 5)]) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _lab(rgb_linear: np.ndarray) -> np.ndarray:
    xyz = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722],
                    [0.0193, 0.1192, 0.9505]]) @ np.clip(rgb_linear, 0.0, 1.0)
    t = xyz / np.array([0.95047, 1.0, 1.08883])
    f = np.where(t > (6 / 29) ** 3, np.cbrt(t), t / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def _least_difference(palette: list[str], sim: np.ndarray) -> float:
    labs = [_lab(sim @ _linear(c)) for c in palette]
    return min(float(np.linalg.norm(a - b)) for a, b in itertools.combinations(labs, 2))


@pytest.mark.parametrize("name, sim", [("deuteranopia", DEUTERANOPIA),
                                       ("protanopia", PROTANOPIA)])
def test_every_pair_of_classes_stays_apart(name: str, sim: np.ndarray) -> None:
    palette = _palette()
    assert len(palette) == 5  # maps.conventions.CLASSES
    assert _least_difference(palette, sim) >= MIN_DELTA_E, name


def test_the_old_palette_fails_the_protanope() -> None:
    assert _least_difference(OLD_PALETTE, PROTANOPIA) < MIN_DELTA_E
