"""The one camera frame and pinhole projection (softarm_cli/geometry.py), and that the
simulator's cameras are placed by it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm_cli.config import load_config
from softarm_cli.geometry import CameraAxes, camera_axes, project_pinhole

POS = (1913.0, -1393.0, 1397.0)
LOOK = (520.0, 0.0, 1050.0)


def test_axes_are_orthonormal_right_handed_and_look_at_the_target():
    a = camera_axes(POS, LOOK)
    m = np.stack([a.right, a.up, a.forward], axis=1)
    np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-12)
    # right x up = -forward: the OpenGL frame (x right, y up, looking along -z)
    np.testing.assert_allclose(np.cross(a.right, a.up), -a.forward, atol=1e-12)
    sight = np.subtract(LOOK, POS)
    np.testing.assert_allclose(a.forward, sight / np.linalg.norm(sight), atol=1e-12)
    assert abs(a.right[2]) < 1e-12  # the image's x axis is horizontal
    assert a.up[2] > 0  # the image's up is the world's up side
    np.testing.assert_allclose(a.rdf_matrix(), a.gl_matrix() @ np.diag([1.0, -1.0, -1.0]))
    back = CameraAxes.from_gl_matrix(a.gl_matrix())
    for name in ("right", "up", "forward"):
        np.testing.assert_array_equal(getattr(back, name), getattr(a, name))


def test_pinhole_puts_the_look_at_point_at_the_centre_and_follows_the_axes():
    a = camera_axes(POS, LOOK)
    w, h, fovy = 565, 350, 30.0
    f = 0.5 * h / math.tan(math.radians(fovy) / 2)
    dist = float(np.linalg.norm(np.subtract(LOOK, POS)))
    pts = np.array([LOOK,
                    np.add(LOOK, 10.0 * a.right),  # 10 mm to the right, same depth
                    np.add(LOOK, 10.0 * a.up),  # 10 mm up: smaller y (rows count down)
                    np.subtract(POS, a.forward)])  # behind the camera
    px = project_pinhole(pts, POS, a, fovy, w, h)
    np.testing.assert_allclose(px[0], [w / 2, h / 2], atol=1e-9)
    np.testing.assert_allclose(px[1], [w / 2 + f * 10.0 / dist, h / 2], atol=1e-9)
    np.testing.assert_allclose(px[2], [w / 2, h / 2 - f * 10.0 / dist], atol=1e-9)
    assert np.isnan(px[3]).all()


@pytest.mark.parametrize("look", [POS, (POS[0], POS[1], 0.0), (POS[0], POS[1], 5000.0)])
def test_a_camera_without_a_frame_is_refused(look):
    with pytest.raises(ValueError, match="camera at"):
        camera_axes(POS, look)


def test_the_simulated_cameras_are_placed_by_camera_axes():
    import mujoco

    from softarm_cli.arm.sim.model import CAMERAS, build_mjcf

    cfg = load_config(None)
    model = mujoco.MjModel.from_xml_string(build_mjcf(cfg))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for name, cam in zip(CAMERAS, (cfg.camera1, cfg.camera2)):
        want = camera_axes(cam.position_mm, cam.look_at_mm).gl_matrix()
        # the MJCF carries the axes to 6 significant digits
        np.testing.assert_allclose(data.camera(name).xmat.reshape(3, 3), want, atol=2e-6)
        np.testing.assert_allclose(data.camera(name).xpos * 1e3, cam.position_mm, atol=1e-3)
