"""oc_jax/report/render.py: a short GIF of a MuJoCo model with the option overlay (skipped without GL),
and the one-line error with the fix when no GL backend works."""

import subprocess

import numpy as np
import pytest
from PIL import Image

from oc_jax.report import render
from oc_jax.report.render import COLORS, RenderError, gl_backend, mj_model_of, render_qpos


def _gl_or_skip():
    try:
        return gl_backend()
    except RenderError as e:
        pytest.skip(f"no headless OpenGL backend on this machine: {e}")


def test_render_gif_with_option_overlay(tmp_path):
    _gl_or_skip()
    model = mj_model_of("walker2d")
    T = 6
    qpos = np.zeros((T, model.nq))
    qpos[:, 1] = 1.25
    qpos[:, 3] = np.linspace(-0.5, 0.5, T)
    option = np.array([0, 0, 0, 1, 1, 1])
    out = render_qpos(model, qpos, option, np.linspace(0, 1, T), tmp_path / "ep.gif", "walker2d",
                      dt=0.04, size=(96, 72))
    im = Image.open(out)
    assert im.n_frames == T and im.size == (96, 72)
    for k in (0, 5):  # the top-left pixel is the active option's colour
        im.seek(k)
        px = np.asarray(im.convert("RGB"))[1, 1].astype(int)
        assert np.abs(px - np.array(COLORS[option[k]])).max() <= 12, (k, px)


def test_no_gl_is_a_one_line_error_with_the_fix(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
    monkeypatch.setattr(render, "_chosen", None)
    with pytest.raises(RenderError) as e:
        gl_backend()
    msg = str(e.value)
    assert "\n" not in msg and "libosmesa6" in msg and "oc-jax eval" in msg


@pytest.mark.parametrize("off", ["disable", "OFF", "0"])
def test_mujoco_gl_disable_picks_a_backend_as_if_unset(monkeypatch, off):
    """oc-jax's commands set MUJOCO_GL=disable for themselves (oc_jax/quiet.py): rendering still
    probes EGL, then OSMesa, in its child, as with MUJOCO_GL unset."""
    tried = []

    def fake_run(argv, env, **kw):
        tried.append(env["MUJOCO_GL"])
        return subprocess.CompletedProcess(argv, 1 if env["MUJOCO_GL"] == "egl" else 0, "", "no egl")

    monkeypatch.setenv("MUJOCO_GL", off)
    monkeypatch.setattr(render, "_chosen", None)
    monkeypatch.setattr(render.subprocess, "run", fake_run)
    assert gl_backend() == "osmesa" and tried == ["egl", "osmesa"]
