"""Video of an evaluation episode with MuJoCo's renderer, the active option drawn on every frame.

`render_episode(run_dir, eval_dir, episode)` draws an evaluation episode as the evaluated env's render
spec says (`oc_jax.envs.base.RenderSpec`, from `registry.render_spec`): for MuJoCo envs (the v5
tasks on either engine and on the host, brax's ports) it replays the recorded qpos (physics.npz of
an `oc-jax eval`) through `mujoco.Renderer` on the spec's model and camera, draws a bar in the
active option's colour with "option w  beta=..  t=.." on each frame (pillow), and writes a GIF
(pillow, already a matplotlib dependency) or an MP4 (needs the optional imageio-ffmpeg). Frames are
subsampled to at most 25 per second of simulated time, played in real time.

Headless OpenGL: MuJoCo picks its GL backend from `MUJOCO_GL` when it is first imported, so frames
are rendered in a short child process (`python -m oc_jax.report.render ...`, numpy + mujoco + pillow only)
whose `MUJOCO_GL` is the first backend that works: `$MUJOCO_GL` if set to a backend, else EGL, then
OSMesa (`disable`, which oc-jax's commands set for themselves when it is unset, picks none).
So the imports of the parent's work (jax, the agent, the trace files, yaml) sit inside its functions.
A machine with neither gets a one-line `RenderError` naming the fix; eval and plots do not need GL.

QuadX (the twin and PyFlyt's envs) has no MuJoCo model: the episode's 3-D trajectory coloured by the
active option, with the waypoints, is drawn as a PNG instead (`trajectory_plot`); envs with nothing
else to draw (probes, classic control) get the option timeline as a PNG (`timeline_plot`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from oc_jax.run.folders import OUTPUT_TAG, atomic_file, save_npz

GL_BACKENDS = ("egl", "osmesa")
GL_OFF = ("disable", "disabled", "off", "false", "0")  # MuJoCo's values for "no GL context"
MAX_FPS = 25.0
FPS_RANGE = (0.01, 1000.0)  # --fps: a GIF frame lasts a whole number of ms, at most ~100 s
MAX_SIZE = 8192  # --size W H: pixels each
# tab10, as the plots (RGB 0-255)
COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
          (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
GL_FIX = ("install EGL (apt-get install libegl1 libgl1-mesa-dri) or OSMesa (apt-get install "
          "libosmesa6), or set MUJOCO_GL to a working backend; `oc-jax eval` and `oc-jax "
          "plot-options` work without OpenGL")

_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="1"/></worldbody></mujoco>')
r = mujoco.Renderer(m, 16, 16); d = mujoco.MjData(m); mujoco.mj_forward(m, d)
r.update_scene(d); assert r.render().shape == (16, 16, 3)
"""


class RenderError(RuntimeError):
    """No headless OpenGL backend, or nothing to render (one line, with the fix)."""


def _gl_env(backend: str) -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}


_chosen: str | None = None


def gl_backend() -> str:
    """The first MuJoCo GL backend that renders here ($MUJOCO_GL if set, else egl, osmesa)."""
    global _chosen
    if _chosen is not None:
        return _chosen
    wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
    if wanted in GL_OFF:  # oc-jax's own default (oc_jax/quiet.py): the physics needs no GL
        wanted = ""
    candidates = (wanted,) if wanted else GL_BACKENDS
    errors = []
    for b in candidates:
        try:
            r = subprocess.run([sys.executable, "-c", _PROBE], env=_gl_env(b), capture_output=True,
                               text=True, timeout=120)
        except subprocess.TimeoutExpired:
            errors.append(f"{b}: timed out")
            continue
        if r.returncode == 0:
            _chosen = b
            return b
        last = (r.stderr.strip().splitlines() or ["failed"])[-1]
        errors.append(f"{b}: {last[:120]}")
    raise RenderError(f"no headless OpenGL for MuJoCo (tried MUJOCO_GL={', '.join(errors)}); fix: "
                      f"{GL_FIX}")


def render_qpos(model, qpos: np.ndarray, option: np.ndarray, beta: np.ndarray, out: Path,
                camera: dict[str, Any] | None = None, dt: float = 0.04, fps: float | None = None,
                size: tuple[int, int] = (480, 360), max_frames: int = 1000) -> Path:
    """Render qpos [T, nq] with the option overlay into `out` (.gif / .mp4), in a child process;
    `camera`: a render spec's camera settings (`envs.base.RenderSpec`; None: the model's framing)."""
    import mujoco  # start-up: MUJOCO_GL is read at the first import

    out = Path(out)
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise RenderError(f"--out '{out}': must end in .gif or .mp4")
    backend = gl_backend()
    stride = max(1, int(np.ceil(1.0 / (dt * MAX_FPS) - 1e-6))) if fps is None else 1
    fps = 1.0 / (dt * stride) if fps is None else fps
    idx = np.arange(0, len(qpos), stride)[:max_frames]
    with tempfile.TemporaryDirectory() as tmp, atomic_file(out) as part:  # renamed into place at the end
        mujoco.mj_saveModel(model, str(Path(tmp) / "model.mjb"), None)
        save_npz(Path(tmp) / "frames.npz", qpos=qpos[idx], option=option[idx], beta=beta[idx],
                 step=idx)
        spec = {"model": str(Path(tmp) / "model.mjb"), "frames": str(Path(tmp) / "frames.npz"),
                "out": str(part), "fps": fps, "size": list(size), "camera": dict(camera or {})}
        r = subprocess.run([sys.executable, "-m", "oc_jax.report.render", json.dumps(spec)],
                           env=_gl_env(backend), capture_output=True, text=True, timeout=1800)
        if r.returncode != 0:
            last = (r.stderr.strip().splitlines() or ["failed"])[-1]
            raise RenderError(f"rendering with MUJOCO_GL={backend} failed: {last[:300]}")
    return out


def check_render(eval_dir: str | Path, env_name: str, episode: int, out: str | Path | None = None,
                 fps: float | None = None, size: tuple[int, int] = (480, 360),
                 max_frames: int = 1000, overwrite: bool = False) -> Path:
    """The arguments of drawing episode `episode` of the evaluation in `eval_dir` of `env_name`:
    `--fps` in FPS_RANGE, `--size W H` each in [1, MAX_SIZE], `--max-frames` >= 1, and `--out`
    (default: the render spec's name in `eval_dir`) ending as the env's render spec draws it, new
    (or, with `overwrite`, a file oc-jax wrote), in a folder that exists; .mp4 only with
    imageio-ffmpeg. Else EvalError -> the file to write."""
    import importlib.util  # start-up: kept out of the frame child

    from oc_jax.envs.registry import render_spec  # start-up: kept out of the frame child
    from oc_jax.report.agent import EvalError  # start-up: kept out of the frame child
    from oc_jax.run.preflight import check_count, check_new_file  # start-up: kept out of the frame child

    spec = render_spec(env_name)  # what the env can show, and how
    low, high = FPS_RANGE
    if fps is not None and not (isinstance(fps, (int, float)) and low <= fps <= high):
        raise EvalError(f"--fps: must be a number in [{low:g}, {high:g}] (got {fps!r})")
    check_count(size[0], "--size W", 1, MAX_SIZE, error=EvalError)
    check_count(size[1], "--size H", 1, MAX_SIZE, error=EvalError)
    check_count(max_frames, "--max-frames", error=EvalError)
    path = Path(out) if out is not None else Path(eval_dir) / spec.default_name(episode)
    check_new_file(path, spec.suffixes, overwrite=overwrite, error=EvalError)
    if out is not None and not path.parent.is_dir():
        raise EvalError(f"--out '{path}': folder '{path.parent}' does not exist")
    if path.suffix.lower() == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise EvalError(f"--out '{path}': MP4 needs imageio-ffmpeg (pip install imageio "
                        "imageio-ffmpeg), or write a .gif")
    return path


def render_episode(run_dir: str | Path, eval_dir: str | Path, episode: int = 0,
                   out: str | Path | None = None, fps: float | None = None,
                   size: tuple[int, int] = (480, 360), max_frames: int = 1000,
                   overwrite: bool = False) -> Path:
    """`oc-jax render`: evaluation episode `episode` drawn as the evaluated env's render spec says
    (`registry.render_spec`): a video of MuJoCo frames, a 3-D trajectory, or the option timeline
    -> the file written. The arguments are checked first (`eval_files.check_episode`,
    `check_render`)."""
    import yaml  # start-up: kept out of the frame child

    from oc_jax.envs.registry import render_spec  # start-up: kept out of the frame child
    from oc_jax.report.agent import EvalError  # start-up: kept out of the frame child
    from oc_jax.report.eval_files import (  # start-up: kept out of the frame child
        check_episode,
        evaluated_env,
        evaluation_episodes,
        read_trace,
    )

    run_dir, eval_dir = Path(run_dir), Path(eval_dir)
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    env_name = evaluated_env(eval_dir, cfg["env"])
    check_episode(episode, evaluation_episodes(eval_dir))
    out = check_render(eval_dir, env_name, episode, out, fps, size, max_frames, overwrite)
    spec = render_spec(env_name)
    if spec.draw == "trajectory":
        return trajectory_plot(eval_dir, episode, int(cfg["num_options"]), env_name, out)
    if spec.draw == "timeline":
        return timeline_plot(eval_dir, episode, int(cfg["num_options"]), env_name, out)
    if not (eval_dir / "physics.npz").is_file():
        raise EvalError(f"'{eval_dir}' has no physics.npz (re-run oc-jax eval)")
    phys = np.load(eval_dir / "physics.npz")
    if "qpos" not in phys:
        raise EvalError(f"'{eval_dir}' recorded no qpos (re-run oc-jax eval)")
    valid = phys["valid"][:, episode]
    qpos = phys["qpos"][valid, episode]
    tr = read_trace(eval_dir)
    sel = tr["episode"] == episode
    order = np.argsort(tr["step"][sel])
    option, beta = tr["option"][sel][order], tr["beta"][sel][order]
    model, dt = spec.model()
    return render_qpos(model, qpos, option, beta, out, dict(spec.camera), dt, fps, size,
                       max_frames)


def timeline_plot(eval_dir: Path, episode: int, num_options: int, env_name: str,
                  out: Path) -> Path:
    """Envs with nothing else to draw (probes, classic control): the option timeline of the episode
    (`oc_jax.report.plots.plot_timeline`) as a PNG."""
    from oc_jax.report.agent import EvalError  # start-up: kept out of the frame child
    from oc_jax.report.eval_files import read_trace  # start-up: kept out of the frame child
    from oc_jax.report.plots import plot_timeline  # start-up: kept out of the frame child

    try:
        return plot_timeline(read_trace(eval_dir), episode, num_options, env_name, out)
    except ValueError as e:
        raise EvalError(str(e)) from None


def trajectory_plot(eval_dir: Path, episode: int, num_options: int, env_name: str,
                    out: Path) -> Path:
    """QuadX (no MuJoCo model): the 3-D trajectory of an evaluation episode coloured by the active
    option, with the waypoints, as a PNG (`oc_jax.report.plots.plot_trajectory_3d`)."""
    from oc_jax.report.agent import EvalError  # start-up: kept out of the frame child
    from oc_jax.report.eval_files import read_trace  # start-up: kept out of the frame child
    from oc_jax.report.plots import plot_trajectory_3d  # start-up: kept out of the frame child

    if not (eval_dir / "physics.npz").is_file():
        raise EvalError(f"'{eval_dir}' has no physics.npz (re-run oc-jax eval)")
    phys = np.load(eval_dir / "physics.npz")
    if "position" not in phys:
        raise EvalError(f"'{eval_dir}' recorded no drone positions")
    valid = phys["valid"][:, episode]
    tr = read_trace(eval_dir)
    sel = tr["episode"] == episode
    option = tr["option"][sel][np.argsort(tr["step"][sel])]
    targets = phys["targets"][episode] if "targets" in phys else np.zeros((0, 3), np.float32)
    ret = float(tr["reward"][sel].sum())
    return plot_trajectory_3d(phys["position"][valid, episode], option, targets,
                              num_options, out, f"{env_name}: eval episode {episode}, "
                              f"{int(valid.sum())} steps, return {ret:.1f}")


# -- the child process: numpy + mujoco + pillow only ----------------------------------------------
def _draw_overlay(frame: np.ndarray, option: int, beta: float, step: int) -> np.ndarray:
    from PIL import Image, ImageDraw, ImageFont  # start-up: PIL, for frames

    img = Image.fromarray(frame)
    d = ImageDraw.Draw(img)
    h = max(16, frame.shape[0] // 15)
    try:
        font = ImageFont.load_default(size=int(h * 0.7))
    except TypeError:  # pillow < 10.1: fixed-size bitmap font
        font = ImageFont.load_default()
    color = COLORS[option % len(COLORS)]
    d.rectangle([0, 0, frame.shape[1], h], fill=color)
    text = f"option {option}   beta={beta:.2f}   t={step}"
    if isinstance(font, ImageFont.FreeTypeFont):
        d.text((6, h // 2), text, fill=(255, 255, 255), font=font, anchor="lm")
    else:
        d.text((6, max(1, (h - 11) // 2)), text, fill=(255, 255, 255), font=font)
    d.rectangle([0, frame.shape[0] - 4, frame.shape[1], frame.shape[0]], fill=color)
    return np.asarray(img)


def _worker(spec: dict) -> None:
    import mujoco  # start-up: MUJOCO_GL is read at the first import

    model = mujoco.MjModel.from_binary_path(spec["model"])
    w, h = spec["size"]
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, w)
    model.vis.global_.offheight = max(model.vis.global_.offheight, h)
    data = mujoco.MjData(model)
    f = np.load(spec["frames"])
    cam = mujoco.MjvCamera()
    c = spec["camera"]
    if "track_body" in c:
        cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        cam.trackbodyid = c["track_body"]
    else:
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = c.get("lookat", model.stat.center)
    cam.distance = c.get("distance", 1.5 * model.stat.extent)
    cam.elevation, cam.azimuth = c.get("elevation", -15.0), c.get("azimuth", 90.0)
    frames = []
    with mujoco.Renderer(model, h, w) as r:
        for qpos, o, b, t in zip(f["qpos"], f["option"], f["beta"], f["step"]):
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            r.update_scene(data, camera=cam)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False  # no mirrored legs in the floor
            frames.append(_draw_overlay(r.render(), int(o), float(b), int(t)))
    out = Path(spec["out"])
    if out.suffix.lower() == ".gif":
        from PIL import Image  # start-up: PIL, for frames

        imgs = [Image.fromarray(x) for x in frames]
        imgs[0].save(out, format="GIF", save_all=True, append_images=imgs[1:], loop=0,
                     comment=OUTPUT_TAG.encode(),
                     duration=int(round(1000.0 / spec["fps"])), optimize=False)
    else:
        try:
            import imageio.v2 as imageio  # optional: imageio, mp4 only
            import imageio_ffmpeg  # noqa: F401  # optional: mp4 only
        except ImportError:
            raise SystemExit("MP4 needs imageio-ffmpeg: pip install imageio imageio-ffmpeg "
                             "(or write a .gif)") from None
        imageio.mimwrite(out, frames, fps=spec["fps"], macro_block_size=1)


if __name__ == "__main__":
    _worker(json.loads(sys.argv[1]))
