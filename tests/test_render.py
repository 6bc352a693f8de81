"""oc_jax/report/render.py: a short GIF of a MuJoCo model with the option overlay (skipped without GL),
one frame of every family of envs that draws MuJoCo frames, every env's render spec, and the
one-line error with the fix when no GL backend works."""

import subprocess

import numpy as np
import pytest
from PIL import Image

from oc_jax.envs import registry
from oc_jax.envs.base import DRAW_KINDS
from oc_jax.report import render
from oc_jax.report.render import COLORS, RenderError, gl_backend, render_qpos

# one env per family of names: v5 tasks (both engines and `gym:<id>` share the task's spec), brax's
# ports, gymnasium's other MuJoCo envs on the host, the QuadX twin and PyFlyt, the rest (timeline)
FAMILIES = {"InvertedPendulum-v5": "mujoco", "walker2d": "mujoco", "gym:Swimmer-v5": "mujoco",
            "gym:InvertedPendulum-v5": "mujoco", "quadx_waypoints": "trajectory",
            "pyflyt:QuadX-Waypoints-v4": "trajectory", "gym:Pendulum-v1": "timeline",
            "probe_counter": "timeline"}


def _gl_or_skip():
    try:
        return gl_backend()
    except RenderError as e:
        pytest.skip(f"no headless OpenGL backend on this machine: {e}")


def test_render_gif_with_option_overlay(tmp_path):
    _gl_or_skip()
    spec = registry.render_spec("walker2d")
    model, _ = spec.model()
    T = 6
    qpos = np.zeros((T, model.nq))
    qpos[:, 1] = 1.25
    qpos[:, 3] = np.linspace(-0.5, 0.5, T)
    option = np.array([0, 0, 0, 1, 1, 1])
    out = render_qpos(model, qpos, option, np.linspace(0, 1, T), tmp_path / "ep.gif",
                      dict(spec.camera), dt=0.04, size=(96, 72))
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


def test_every_env_says_what_it_can_show():
    """Every registered device env and every host family has a render spec (registry.render_spec,
    without building the env); its panels are among its named quantities; the envs built here say
    the same (`Env.render_spec`), and a v5 task's spec is the same on both engines."""
    from oc_jax.envs.mjx_engine import MJXTaskEnv
    from oc_jax.envs.native import NativeEnv
    from oc_jax.envs.tasks import TASKS

    for name in (*registry.known_envs(), *FAMILIES):
        spec = registry.render_spec(name)
        assert spec.draw in DRAW_KINDS, name
        assert set(spec.panels) <= {q for q, _, _ in spec.quantities}, name
        assert (spec.model is not None) == (spec.draw == "mujoco"), name
        assert spec.default_name(3).endswith(spec.suffixes[0]) and "3" in spec.default_name(3)
    for name, draw in FAMILIES.items():
        assert registry.render_spec(name).draw == draw, name

    def shown(spec):
        return spec.draw, spec.camera, spec.quantities, spec.panels, spec.per_episode

    for name in ("InvertedPendulum-v5", "quadx_waypoints", "probe_counter"):
        assert shown(registry.make_env(name, 10).render_spec) == shown(registry.render_spec(name))
    task = TASKS["InvertedPendulum-v5"]
    assert shown(NativeEnv(task).render_spec) == shown(MJXTaskEnv(task).render_spec)
    assert shown(registry.render_spec("gym:InvertedPendulum-v5")) == shown(NativeEnv(task).render_spec)


@pytest.mark.parametrize("name", [n for n, d in FAMILIES.items() if d == "mujoco"])
def test_one_frame_of_every_mujoco_family(name, tmp_path):
    """The spec's model (loaded when drawn) renders at its initial qpos, with the option bar."""
    _gl_or_skip()
    spec = registry.render_spec(name)
    model, dt = spec.model()
    assert dt > 0
    out = render_qpos(model, np.asarray(model.qpos0)[None], np.array([2]), np.array([0.5]),
                      tmp_path / "one.gif", dict(spec.camera), dt, size=(32, 24))
    im = Image.open(out)
    assert im.n_frames == 1 and im.size == (32, 24)
    px = np.asarray(im.convert("RGB"))[1, 1].astype(int)
    assert np.abs(px - np.array(COLORS[2])).max() <= 12
