"""Arm wrappers (arm/wrappers.py): a change to the plant applied around a real simulated
arm by the config, seen by the controller from the given time on and not before; a
plug-in wrapper found through its entry point (a real dist-info on sys.path)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from softarm_cli.arm.factory import make_arm
from softarm_cli.arm.protocol import Arm
from softarm_cli.arm.sim import SimArm
from softarm_cli.arm.wrappers import KnockCamera, ReplaceTube, shift_image, unwrap
from softarm_cli.config import config_from_toml, dump_toml, load_config
from softarm_cli.errors import ConfigError
from softarm_cli.record.events import Observation
from softarm_cli.record.reader import open_recording
from softarm_cli.vision.lights import locate

KNOCK = '{kind = "knock-camera", camera = 1, dx_px = 4.0, dy_px = -3.0, at_s = %s}'


def _cfg(*wrappers: str):
    return load_config(None, [f"arm.wrappers=[{', '.join(wrappers)}]"] if wrappers else [])


def test_the_config_checks_wrappers_on_load_and_writes_them_back():
    cfg = _cfg(KNOCK % "20.0", '{kind = "replace-tube", joint = 3, force_scale = 1.5}')
    (k1, p1), (k2, p2) = cfg.arm.wrappers
    assert (k1, p1.camera, p1.dx_px, p1.dy_px, p1.at_s) == ("knock-camera", 1, 4.0, -3.0, 20.0)
    assert (k2, p2.joint, p2.force_scale) == ("replace-tube", 3, 1.5)
    assert config_from_toml(dump_toml(cfg)) == cfg  # a recording's config reads back
    assert load_config(None).arm.wrappers == ()
    # without wrappers the key is not written: the text is the one recorded before it existed
    assert "wrappers" not in dump_toml(load_config(None))
    with pytest.raises(ConfigError, match=r"arm\.wrappers\[0\]\.kind = 'dent': no such arm "
                                          r"wrapper; installed: knock-camera, replace-tube$"):
        _cfg('{kind = "dent"}')
    with pytest.raises(ConfigError, match=r"arm\.wrappers\[0\]\.camera: 3 is out of range"):
        _cfg('{kind = "knock-camera", camera = 3}')
    with pytest.raises(ConfigError, match=r"unknown key 'arm\.wrappers\[1\]\.dz_px'"):
        _cfg(KNOCK % "0.0", '{kind = "knock-camera", dz_px = 1.0}')


def test_a_toml_file_applies_them_as_an_array_of_tables(tmp_path):
    f = tmp_path / "knocked.toml"
    f.write_text('[[arm.wrappers]]\nkind = "knock-camera"\ncamera = 2\ndx_px = 1.5\n')
    (kind, p), = load_config(f).arm.wrappers
    assert kind == "knock-camera" and p.camera == 2 and p.dx_px == 1.5


def test_shift_image_moves_the_content_and_repeats_the_border():
    img = np.arange(5 * 6, dtype=np.uint8).reshape(5, 6)
    out = shift_image(img, 2.0, -1.0)
    assert np.array_equal(out[:-1, 2:], img[1:, :-2])
    assert np.array_equal(out[:, 0], out[:, 1])  # came in from the left edge
    half = shift_image(img, 0.5, 0.0)
    assert np.array_equal(half[:, 1:], np.rint((img[:, :-1].astype(float) + img[:, 1:]) / 2))


def test_the_knocked_camera_sees_the_lights_moved_from_its_time_on_and_not_before():
    cfg = _cfg(KNOCK % "30.0")
    knocked, plain = make_arm(cfg, seed=0), SimArm(cfg, seed=0)
    try:
        assert isinstance(knocked, KnockCamera) and isinstance(knocked, Arm)
        assert isinstance(unwrap(knocked), SimArm)
        p = list(cfg.arm.home_pressure_psi)
        p[1] += 4.0
        for arm in (knocked, plain):
            arm.command(p)
            arm.settle()
        assert knocked.now() < 30.0
        before = knocked.capture(), plain.capture()
        assert all(np.array_equal(a, b) for a, b in zip(before[0].images, before[1].images))
        assert knocked.ground_truth() == plain.ground_truth()
        for arm in (knocked, plain):
            arm.rest(30.0)
        after, ref = knocked.capture(), plain.capture()
        assert after.t_s >= 30.0 and after.t_s == ref.t_s
        assert np.array_equal(after.images[1], ref.images[1])  # camera 2 untouched
        assert np.array_equal(after.images[0][:-3, 4:], ref.images[0][3:, :-4])
        # what vision finds: camera 1's lights 4 px right and 3 px up, camera 2's the same
        seen, truth = locate(after, cfg.vision), locate(ref, cfg.vision)
        assert seen.u is not None and truth.u is not None
        du = np.subtract(seen.u, truth.u)
        assert du == pytest.approx([4.0, -3.0, 0.0, 0.0], abs=1e-6)
        gt, gt_ref = knocked.ground_truth(), plain.ground_truth()
        assert np.subtract(gt.lights_px, gt_ref.lights_px).ravel() == pytest.approx(
            [4.0, -3.0, 4.0, -3.0, 0.0, 0.0, 0.0, 0.0])
        assert gt.joint_angles_deg == gt_ref.joint_angles_deg
    finally:
        knocked.close()
        plain.close()


def test_a_replaced_tube_changes_the_posture_from_its_time_on_and_not_before():
    cfg = _cfg('{kind = "replace-tube", joint = 2, force_scale = 2.0, at_s = 25.0}')
    wrapped, plain = make_arm(cfg, seed=0), SimArm(cfg, seed=0)
    try:
        assert isinstance(wrapped, ReplaceTube)
        npp = unwrap(wrapped).tubes.n_per_psi[1]
        for pressures in ([30.0, 40.0, 34.0, 37.0, 37.0], [30.0, 20.0, 30.0, 37.0, 37.0]):
            for arm in (wrapped, plain):
                arm.command(pressures)
                arm.settle()
            assert wrapped.now() < 25.0
            assert wrapped.ground_truth() == plain.ground_truth()
        assert not wrapped.replaced
        for arm in (wrapped, plain):
            arm.rest(25.0)
            arm.command([30.0, 40.0, 34.0, 37.0, 37.0])
            arm.settle()
        assert wrapped.replaced
        assert unwrap(wrapped).tubes.n_per_psi[1] == pytest.approx(2.0 * npp)
        a, b = wrapped.ground_truth(), plain.ground_truth()
        # twice the pull per psi: gravity bends joint 2 less at the same pressures
        assert abs(a.joint_angles_deg[1] - b.joint_angles_deg[1]) > 0.2
        assert a.tube_temperature_c[1] < b.tube_temperature_c[1]  # the new pair is cool
    finally:
        wrapped.close()
        plain.close()


class _NoTubes:
    """An Arm that is not the simulator (as a real arm): its tubes cannot be swapped."""

    def __init__(self, arm):
        self.inner, self.closed = arm, False
        self.n_joints, self.pressure_max_psi = arm.n_joints, arm.pressure_max_psi

    def close(self):
        self.closed = True
        self.inner.close()


def test_replace_tube_refuses_an_arm_without_the_simulators_seam_and_closes_it():
    from softarm_cli.arm.wrappers import apply_wrappers

    cfg = _cfg('{kind = "replace-tube"}')
    arm = _NoTubes(SimArm(load_config(None), seed=0))
    with pytest.raises(ConfigError, match="needs an arm whose tubes can be replaced"):
        apply_wrappers(arm, cfg.arm.wrappers)
    assert arm.closed


@pytest.mark.slow
def test_train_sees_the_knock_at_its_time_and_the_same_run_before_it(tmp_path, train_run):
    """Two real `softarm train` runs, same seed: without and with camera 1 knocked at an
    arm time between two observations. Every observation before it is the same; the
    first after it sees camera 1's lights 4 px right and 3 px up, camera 2's unchanged."""
    sets = ("record.camera_frames=false",)
    plain = train_run(tmp_path / "plain.mcap", 6, *sets)
    obs = [e for e in open_recording(plain).events(kinds=(Observation,))]
    k = len(obs) // 2
    at = (obs[k - 1].t_s + obs[k].t_s) / 2
    knocked = train_run(tmp_path / "knocked.mcap", 6, *sets,
                        "arm.wrappers=[" + KNOCK % repr(at) + "]")
    kobs = [e for e in open_recording(knocked).events(kinds=(Observation,))]
    for a, b in zip(obs[:k], kobs[:k]):
        assert (a.step, a.move, a.t_s, a.u) == (b.step, b.move, b.t_s, b.u)
    assert kobs[k].t_s == obs[k].t_s and kobs[k].u is not None and obs[k].u is not None
    assert np.subtract(kobs[k].u, obs[k].u) == pytest.approx([4.0, -3.0, 0.0, 0.0], abs=1e-6)


PLUGIN = '''
"""A plug-in arm wrapper: camera 2's frames dimmed by a factor from a given time."""
from dataclasses import dataclass

import numpy as np

from softarm_cli.arm.protocol import Frames
from softarm_cli.arm.wrappers import ArmWrapper, param


@dataclass(frozen=True)
class DimParams:
    factor: float = param(0.5, "brightness kept, 0..1", 0.0, 1.0)
    at_s: float = param(0.0, "from when, arm clock, s", 0.0)


class DimCamera(ArmWrapper):
    Params = DimParams

    def capture(self):
        f = self.arm.capture()
        if f.t_s < self.params.at_s:
            return f
        dim = (f.images[1] * self.params.factor).astype(np.uint8)
        return Frames(t_s=f.t_s, images=(f.images[0], dim))
'''

PROBE = '''
import json, numpy as np
from softarm_cli.arm.factory import make_arm
from softarm_cli.arm.sim import SimArm
from softarm_cli.arm.wrappers import ARM_WRAPPERS
from softarm_cli.config import load_config
from softarm_cli.errors import ConfigError
cfg = load_config(None, ['arm.wrappers=[{kind = "dim-camera", factor = 0.25}]'])
a, b = make_arm(cfg, seed=0), SimArm(cfg, seed=0)
fa, fb = a.capture(), b.capture()
out = {"names": ARM_WRAPPERS.names(), "origin": ARM_WRAPPERS.origin("dim-camera"),
       "cam1_same": bool(np.array_equal(fa.images[0], fb.images[0])),
       "cam2_dimmed": bool(np.array_equal(fa.images[1], (fb.images[1] * 0.25).astype(np.uint8))),
       "cam2_changed": not np.array_equal(fa.images[1], fb.images[1])}
try:
    load_config(None, ['arm.wrappers=[{kind = "dim-camera", factor = 2.0}]'])
except ConfigError as e:
    out["bad"] = str(e)
a.close(); b.close()
print(json.dumps(out))
'''


def test_a_plugin_wrapper_is_found_by_its_entry_point_and_applied(tmp_path, softarm_exe):
    (tmp_path / "softarm_dim_camera.py").write_text(PLUGIN)
    dist = tmp_path / "softarm_dim_camera-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: softarm-dim-camera\n"
                                   "Version: 0.1\n")
    (dist / "entry_points.txt").write_text(textwrap.dedent("""\
        [softarm.arm_wrappers]
        dim-camera = softarm_dim_camera:DimCamera
        """))
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    res = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["names"] == ["dim-camera", "knock-camera", "replace-tube"]
    assert got["origin"] == "softarm-dim-camera"
    assert got["cam1_same"] and got["cam2_dimmed"] and got["cam2_changed"]
    assert "arm.wrappers[0].factor: 2.0 is out of range; allowed 0.0 .. 1.0" in got["bad"]
    # the CLI: an unknown kind is one line listing the installed ones, the plug-in's too
    res = subprocess.run([softarm_exe, "config", "show", "--set",
                          'arm.wrappers=[{kind = "dent"}]'], env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1].endswith(
        "no such arm wrapper; installed: dim-camera, knock-camera, replace-tube")
