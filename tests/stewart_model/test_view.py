"""Tests of stewart.view: configurations, HTML export, the CLI and a browser render."""

from __future__ import annotations

import base64
import re
import subprocess
import sys

import numpy as np
import pytest

from stewart import geometry as geo
from stewart.cli import main
from stewart.description.urdf import COLORS
from stewart.exceptions import InputError
from stewart.view import configuration_with_ball, sweep_configurations, write_html

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
    "--window-size=800,600",
]


@pytest.fixture(scope="module")
def sm(stewart):
    return stewart  # conftest's session model (``kin`` comes from conftest too)


def _commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a static page, decoded."""
    import umsgpack

    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)',
                       html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


# ---------------------------------------------------------------------------- no browser
def test_import_is_cheap():
    code = ("import sys, stewart.view; "
            "print(any(m == 'meshcat' or m.startswith(('meshcat.', 'pinocchio.visualize')) "
            "for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == "False"


def test_write_html_is_self_contained(sm, tmp_path):
    path = write_html(sm, tmp_path / "sub" / "home.html")
    html = path.read_text(encoding="utf-8")
    assert "new MeshCat.Viewer" in html
    assert "handle_command_bytearray" in html
    assert len(html) > 500_000  # meshcat's main.min.js is inlined
    assert "<script src" not in html
    commands = _commands(html)
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    assert "/meshcat/pinocchio/visuals/plate_0" in objects
    assert "/meshcat/pinocchio/visuals/ball_0" in objects
    # The URDF colours reach the materials: plate green, crank orange, ball red.
    colours = {c["path"].rsplit("/", 1)[1]: c["object"]["materials"][0]["color"]
               for c in commands if c["type"] == "set_object"
               and c["path"].startswith("/meshcat/pinocchio/visuals/")}
    for node, material in (("plate_0", "plate"), ("crank_1_0", "crank"), ("ball_0", "ball"),
                           ("rod_1_0", "rod"), ("servo_1_body_0", "servo")):
        packed = colours[node]
        rgb = np.array([packed >> 16, (packed >> 8) & 255, packed & 255])
        np.testing.assert_allclose(rgb, 255 * np.array(COLORS[material][:3]), atol=1.01)
    # The camera is set directly on meshcat's nodes.
    props = {(c["path"], c["property"]) for c in commands if c["type"] == "set_property"}
    assert ("/Cameras/default/rotated/<object>", "position") in props


def test_configuration_with_ball_on_tilted_plate(sm, kin):
    p = sm.params
    pose = geo.home_pose(p) + np.array([0.004, -0.003, 0.004, 0.12, -0.07, 0.05])
    ik = kin.inverse(pose)
    assert ik.found, ik.reason
    q_in = ik.q.copy()
    q = configuration_with_ball(sm, ik.q)
    np.testing.assert_array_equal(ik.q, q_in)  # the input is not modified
    changed = np.flatnonzero(q != q_in)
    assert set(changed) <= set(sm.index.ball_q.tolist())
    rot = geo.rotation_matrix(*pose[3:])
    normal = rot[:, 2]
    centre = q[sm.index.ball_q[:3]]
    expected = pose[:3] + (p.plate_surface_height + p.ball_radius) * normal
    np.testing.assert_allclose(centre, expected, atol=1e-12)
    offset = centre - pose[:3]
    assert offset @ normal == pytest.approx(p.plate_surface_height + p.ball_radius, abs=1e-12)
    np.testing.assert_allclose(offset - (offset @ normal) * normal, 0.0, atol=1e-12)
    quat = q[sm.index.ball_q[3:]]
    assert np.linalg.norm(quat) == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(InputError):
        configuration_with_ball(sm, q[:-1])


def test_sweep_configurations_follow_the_tilt_circle(sm, kin):
    p = sm.params
    configs = sweep_configurations(sm, kin, frames=16, amplitude=0.2)
    assert len(configs) == 16
    home = geo.home_pose(p)
    for k, q in enumerate(configs):
        theta = 2 * np.pi * k / 16
        pose = sm.plate_pose(q)
        tilt = np.array([0, 0, 0, 0.2 * np.cos(theta), 0.2 * np.sin(theta), 0])
        np.testing.assert_allclose(pose, home + tilt, atol=1e-9)
        assert np.max(np.abs(kin.residual(q))) < 1e-9
        np.testing.assert_allclose(configuration_with_ball(sm, q), q, atol=1e-12)
    with pytest.raises(InputError):
        sweep_configurations(sm, kin, frames=2)


def test_sweep_html_contains_an_animation(sm, kin, tmp_path):
    html = write_html(sm, tmp_path / "sweep.html", sweep=True, kin=kin, frames=12
                      ).read_text(encoding="utf-8")
    animations = [c for c in _commands(html) if c["type"] == "set_animation"]
    assert len(animations) == 1
    assert animations[0]["options"]["play"] is True
    clips = {a["path"]: a["clip"] for a in animations[0]["animations"]}
    plate = clips["/meshcat/pinocchio/visuals/plate_0"]
    tracks = {t["name"]: t for t in plate["tracks"]}
    assert len(tracks[".quaternion"]["keys"]) == 12
    quats = np.array([k["value"] for k in tracks[".quaternion"]["keys"]])
    assert np.ptp(quats[:, 0]) > 0.1 and np.ptp(quats[:, 1]) > 0.1  # the plate tilts
    assert "/meshcat/pinocchio/visuals/ball_0" in clips
    assert "/meshcat/pinocchio/visuals/base_link_0" not in clips  # fixed parts stay put


def test_cli_view_pose_html(home, tmp_path, capsys):
    out = tmp_path / "pose.html"
    code = main(["view", "--pose", f"0.003,0,{home[2]:.6f},4,-3,10", "--deg",
                 "--html", str(out)])
    assert code == 0
    assert out.is_file() and "new MeshCat.Viewer" in out.read_text(encoding="utf-8")
    assert str(out) in capsys.readouterr().out


def test_cli_view_servos_html(tmp_path):
    out = tmp_path / "servos.html"
    assert main(["view", "--servos", "3,-3,3,-3,3,-3", "--deg", "--html", str(out)]) == 0
    assert out.is_file()


def test_cli_view_unreachable_pose_fails(home, tmp_path, capsys):
    out = tmp_path / "never.html"
    code = main(["view", "--pose", f"0,0,{home[2] + 0.05:.6f},0,0,0", "--html", str(out)])
    assert code == 2
    assert "cannot reach" in capsys.readouterr().err
    assert not out.exists()


def test_cli_view_servos_beyond_joint_limits_fail(tmp_path, capsys):
    out = tmp_path / "never.html"
    assert main(["view", "--servos", "45,45,45,45,45,45", "--deg", "--html", str(out)]) == 2
    assert "beyond its limit" in capsys.readouterr().err
    assert not out.exists()


def test_cli_view_live_hold_zero(capsys):
    assert main(["view", "--hold", "0"]) == 0
    assert "meshcat viewer: http://" in capsys.readouterr().out
    assert main(["view", "--hold", "-1"]) == 2


# ---------------------------------------------------------------------------- browser
def _screenshot(chromium, html, png, profile, budget_ms: int = 5000,
                at: float | None = None) -> np.ndarray:
    """A screenshot of ``html``; with ``at`` [s], of its animation paused at that time."""
    from PIL import Image

    address = html.resolve().as_uri() + ("" if at is None else f"#t={at}")
    command = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
               f"--virtual-time-budget={budget_ms}", f"--screenshot={png}", address]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert png.is_file(), f"no screenshot (exit {result.returncode}): {result.stderr[-2000:]}"
    return np.asarray(Image.open(png).convert("RGB"), dtype=float) / 255.0


def _colour_counts(rgb: np.ndarray) -> dict[str, int]:
    """Pixels by hue: Phong shading scales brightness, the hue stays the material's."""
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(rgb)
    hue, saturated = hsv[..., 0] * 360.0, (hsv[..., 1] > 0.5) & (hsv[..., 2] > 0.25)
    return {
        "green": int(np.sum(saturated & (hue > 110) & (hue < 165))),    # plate, hue 138
        "orange": int(np.sum(saturated & (hue > 20) & (hue < 45))),     # cranks, hue 33
        "red": int(np.sum(saturated & ((hue < 12) | (hue > 348)))),     # ball, hue 0
        "white": int(np.sum(np.all(rgb > 0.97, axis=-1))),
    }


@pytest.mark.browser
def test_html_renders_in_headless_chromium(sm, tmp_path, chromium):
    html = write_html(sm, tmp_path / "home.html")
    rgb = _screenshot(chromium, html, tmp_path / "home.png", tmp_path / "profile")
    assert rgb.shape == (600, 800, 3)
    counts = _colour_counts(rgb)
    pixels = rgb.shape[0] * rgb.shape[1]
    assert counts["white"] < 0.5 * pixels, counts  # not a blank page
    assert counts["green"] > 0.04 * pixels, counts  # the plate fills a good part
    assert counts["red"] > 1000, counts
    assert counts["orange"] > 300, counts


@pytest.mark.browser
def test_sweep_html_plays_in_headless_chromium(sm, kin, tmp_path, chromium):
    html = write_html(sm, tmp_path / "sweep.html", sweep=True, kin=kin)
    _assert_plays(chromium, html, tmp_path, (0.7, 2.0), min_red=1000)


def _assert_plays(chromium, html, tmp_path, instants: tuple[float, float], min_red: int) -> None:
    """Two screenshots of an animation, each paused at one of ``instants`` [s] by the page's
    ``#t=`` address: the platform drawn in both, and moved between."""
    early = _screenshot(chromium, html, tmp_path / "early.png", tmp_path / "p1",
                        at=instants[0])
    late = _screenshot(chromium, html, tmp_path / "late.png", tmp_path / "p2",
                       at=instants[1])
    for rgb in (early, late):
        counts = _colour_counts(rgb)
        assert counts["green"] > 0.04 * rgb.shape[0] * rgb.shape[1], counts
        assert counts["red"] > min_red and counts["orange"] > 300, counts
    changed = np.sum(np.abs(early - late).sum(axis=-1) > 0.1)
    assert changed > 5000  # the plate moved between the two instants


@pytest.mark.browser
def test_log_replay_renders_and_moves_in_headless_chromium(sm, params, tmp_path,
                                                           chromium):
    """`stewart replay`'s HTML (stewart.hil.replay) shows the platform, plays the motion."""
    from stewart.hil.replay import write_replay
    from stewart.kinematics.analytic import analytic_ik

    ticks = 400                                         # 2 s of a log at 200 Hz
    poses = np.repeat(geo.home_pose(params)[None], ticks, axis=0)
    poses[:, 3] = 0.15 * np.sin(np.linspace(0, 2 * np.pi, ticks))
    servo = analytic_ik(params, poses).servo_angles
    ball = np.column_stack([np.linspace(-0.06, 0.06, ticks), np.zeros(ticks)])
    html = write_replay(sm, {"servo_angles": servo, "measurement": ball},
                        tmp_path / "replay.html", fps=25)
    _assert_plays(chromium, html, tmp_path, (0.3, 1.3), min_red=500)
