"""The figure writers produce readable images (PNG, animated GIF) and nothing else in the folder."""

import os
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from PIL import Image  # noqa: E402  (matplotlib depends on Pillow)

from jaxcell import ParameterError  # noqa: E402
from jaxcell.contact import Plane  # noqa: E402
from jaxcell.mesh import half_disc  # noqa: E402
from jaxcell.plot import comparison_figure, mesh_figure, transit_animation, transit_snapshots  # noqa: E402


def _moving_circle(n_t=20, s=17):
    """A fake transit: a circle of radius 1 sliding from z = -3 to z = 3 through a tube of radius 1.5."""
    theta = np.linspace(np.pi, 0.0, s)  # rear pole to front pole
    centre = np.linspace(-3.0, 3.0, n_t)
    outline = np.stack([np.broadcast_to(np.sin(theta), (n_t, s)), centre[:, None] + np.cos(theta)], axis=-1)
    return SimpleNamespace(times=np.linspace(0.0, 1.0, n_t), outline=outline, front_z=centre + 1.0, rear_z=centre - 1.0,
                           inlet_z=-1.0, outlet_z=1.0)


def test_figures_are_images(tmp_path):
    x = np.linspace(0.0, 1.5, 20)
    png = comparison_figure(str(tmp_path / "cmp.png"), {"jaxcell": (x, 500 * x)}, references={"thesis": (x, 540 * x)},
                            xlabel="depth (um)", ylabel="force (pN)", notes="a note")
    mesh = half_disc(4.0, refinement=2)
    nodes = np.asarray(mesh.nodes) * np.array([1.05, 0.9])
    mesh_png = mesh_figure(str(tmp_path / "mesh.png"), {"deformed": (nodes, mesh.elements)},
                           obstacles=(Plane(-3.6, 1.0), Plane(9.0, -1.0)))  # the second lies outside the window
    fake = _moving_circle()
    wall = lambda z: 1.5 - 0.3 * np.exp(-np.asarray(z) ** 2)  # noqa: E731
    snaps = transit_snapshots(str(tmp_path / "snaps.png"), fake, wall, n=4)
    gif = transit_animation(str(tmp_path / "transit.gif"), fake, wall, frames=10, fps=5)
    for path in (png, mesh_png, snaps):
        with Image.open(path) as im:
            assert im.format == "PNG" and im.size[0] > 200
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == 10
    assert sorted(os.listdir(tmp_path)) == ["cmp.png", "mesh.png", "snaps.png", "transit.gif"]


def test_bad_figure_paths_and_counts_are_named(tmp_path):
    x = np.linspace(0.0, 1.0, 5)
    with pytest.raises(ParameterError, match="path = .*png"):
        comparison_figure(str(tmp_path / "cmp.pdf"), {"a": (x, x)}, xlabel="x", ylabel="y")
    with pytest.raises(ParameterError, match="does not exist"):
        comparison_figure(str(tmp_path / "missing" / "cmp.png"), {"a": (x, x)}, xlabel="x", ylabel="y")
    with pytest.raises(ParameterError, match="frames = 0"):
        transit_animation(str(tmp_path / "t.gif"), _moving_circle(), lambda z: 1.5 + 0 * np.asarray(z), frames=0)
    assert os.listdir(tmp_path) == []
