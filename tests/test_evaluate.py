"""oc-jax eval / plot-options on a tiny probe run: reproducible returns and traces, files, errors."""

import csv
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_jax.cli import main
from oc_jax.core.agent import make_policy
from oc_jax.core.config import load
from oc_jax.report.agent import EvalError, load_agent
from oc_jax.report.eval_files import read_trace
from oc_jax.report.evaluate import run_eval
from oc_jax.report.plots import plot_timeline
from oc_jax.run import folders

pytestmark = pytest.mark.xdist_group("evaluate")  # one worker: the module's run fixtures run once

TINY = {"env": "probe_counter", "num_envs": 4, "horizon": 64, "num_minibatches": 4,
        "total_steps": 128, "episode_length": 12, "hidden_sizes": [8], "num_seeds": 2}


def make_run(out, overrides):
    """A run folder as `oc-jax train` leaves it (config.yaml, checkpoint, metrics.jsonl), made
    without compiling the training program: initial parameters of 2 seeds, synthetic metric rows."""
    import yaml

    from oc_jax.core.analysis import option_stats
    from oc_jax.core.config import to_dict
    from oc_jax.core.train import make_train, seed_keys
    from oc_jax.run.drivers import save_device
    from oc_jax.run.metrics import metric_rows

    out.mkdir(parents=True)
    cfg = load(None, {**TINY, **overrides})
    (out / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    trainer = make_train(cfg)
    state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(seed_keys(0, 2), cfg.hparams())
    save_device(out, 2, state, {"env_steps": 128, "metric_rows": 0, "config": to_dict(cfg)})
    rng = np.random.default_rng(0)
    T, N, O, U = 16, 4, 2, 6
    per_update = []
    for _ in range(2 * U):
        term = rng.uniform(size=(T, N)) < 0.3
        per_update.append({**option_stats(rng.integers(0, O, (T, N)), term, rng.integers(1, 9, (T, N)),
                                          term, np.zeros((T, N), bool), rng.uniform(size=(T, N, O)),
                                          np.full((T, N, O), 0.5), O),
                           "episode_return": 1.0, "env_steps": 0})
    metrics = {k: np.array([[per_update[i * U + u][k] for u in range(U)] for i in range(2)])
               for k in per_update[0]}
    metrics["env_steps"] = np.tile(64 * np.arange(1, U + 1), (2, 1))
    with open(out / "metrics.jsonl", "w") as f:
        for r in metric_rows(metrics, [0, 1]):
            f.write(json.dumps(r) + "\n")
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """An issue-4 agent: normalised observations and rewards, the learned softmax policy over options."""
    return make_run(tmp_path_factory.mktemp("evalrun") / "run",
                    {"normalize_obs": True, "normalize_reward": True, "option_policy": "softmax"})


def _read(path):
    return path.read_text()


def test_same_seed_same_returns_and_traces(run_dir, tmp_path):
    a = run_eval(run_dir, episodes=3, seed=5, out=tmp_path / "a")
    b = run_eval(run_dir, episodes=3, seed=5, out=tmp_path / "b")
    assert a["returns"] == b["returns"] and len(a["returns"]) == 3
    assert _read(tmp_path / "a" / "trace.csv") == _read(tmp_path / "b" / "trace.csv")
    run_eval(run_dir, episodes=3, seed=6, out=tmp_path / "c")
    assert _read(tmp_path / "a" / "trace.csv") != _read(tmp_path / "c" / "trace.csv")
    # counter env: reward t at step t, 12-step episodes (time limit) -> return 1 + ... + 12 (the raw
    # return, though the agent learns from normalised rewards)
    assert a["returns"] == [78.0] * 3 and a["lengths"] == [12] * 3
    tr = read_trace(tmp_path / "a")
    assert len(tr["step"]) == 3 * 12 and set(tr["option"]) <= {0, 1}
    assert np.all((tr["beta"] >= 0) & (tr["beta"] <= 1))
    with open(tmp_path / "a" / "returns.csv") as f:
        assert next(csv.reader(f)) == ["episode", "return", "length"]
    usage = a["option_stats"]["option_usage"]
    counts = np.bincount(tr["option"], minlength=2) / len(tr["option"])
    np.testing.assert_allclose(usage, counts, rtol=1e-5)  # stats over exactly the written steps


def test_deterministic_is_reproducible_and_uses_the_mean_action(run_dir, tmp_path):
    a = run_eval(run_dir, episodes=3, deterministic=True, seed=1, out=tmp_path / "a")
    b = run_eval(run_dir, episodes=3, deterministic=True, seed=1, out=tmp_path / "b")
    assert a["deterministic"] and a["returns"] == b["returns"] == [78.0] * 3  # raw, unscaled rewards
    assert a["option_stats"]["option_entropy"] < 1e-3  # greedy softmax selector: one-hot pi_Omega
    assert _read(tmp_path / "a" / "trace.csv") == _read(tmp_path / "b" / "trace.csv")
    agent = load_agent(run_dir)
    obs = jnp.array([[0.0, 0.5], [3.0, 0.1]])
    option = jnp.array([1, 0])
    action, _ = make_policy(agent.nets, True).act(agent.params, obs, option, jax.random.PRNGKey(0))
    mean, _ = agent.nets.pi(agent.params, obs)
    np.testing.assert_array_equal(action, mean[jnp.arange(2), option])


def test_agent_seed_and_errors(run_dir, tmp_path):
    a0, a1 = load_agent(run_dir, 0), load_agent(run_dir, 1)
    assert a0.seed == 0 and a1.seed == 1
    assert not np.array_equal(a0.params["critic"]["params"]["q"]["Dense_0"]["kernel"],
                              a1.params["critic"]["params"]["q"]["Dense_0"]["kernel"])
    with pytest.raises(EvalError, match="--agent 7"):
        load_agent(run_dir, 7)
    with pytest.raises(EvalError, match="not a run folder"):
        load_agent(tmp_path)
    out = tmp_path / "e"
    assert main(["eval", str(run_dir), "--episodes", "3", "--out", str(out)]) == 0
    assert main(["eval", str(run_dir), "--episodes", "3", "--out", str(out)]) == 2  # never overwritten
    assert main(["eval", str(run_dir), "--episodes", "3", "--out", str(out), "--overwrite"]) == 0
    assert main(["eval", str(run_dir), "--episodes", "0", "--out", str(tmp_path / "f")]) == 2
    assert main(["render", str(run_dir), "--eval", str(out), "--out", str(tmp_path / "e.mp4")]) == 2


def test_the_api_is_held_to_the_rules_the_command_line_is(run_dir, tmp_path):
    """Each rule of eval and render has one owner, which the pre-flight calls: the Python API
    refuses what `oc-jax` refuses, with the same line, before anything is written."""
    from oc_jax.report.render import render_episode

    with pytest.raises(EvalError, match=r"--episodes: must be an integer in \[1, 10000\] \(got 10001\)"):
        run_eval(run_dir, episodes=10001, out=tmp_path / "a")
    with pytest.raises(EvalError, match="--agent 7: must be one of the run's seeds 0..1"):
        run_eval(run_dir, agent_seed=7, out=tmp_path / "a")
    assert not (tmp_path / "a").exists()
    run_eval(run_dir, episodes=2, out=tmp_path / "a")
    with pytest.raises(EvalError, match="evaluation folder '.*' already exists and is not empty"):
        run_eval(run_dir, episodes=2, out=tmp_path / "a")
    with pytest.raises(EvalError, match=r"--episode 2: must be in 0..1 \(the evaluation's episodes\)"):
        render_episode(run_dir, tmp_path / "a", 2)
    with pytest.raises(EvalError, match="must end in .png or .pdf"):
        render_episode(run_dir, tmp_path / "a", 1, out=tmp_path / "x.gif")
    with pytest.raises(EvalError, match=r"--fps: must be a number in \[0.01, 1000\]"):
        render_episode(run_dir, tmp_path / "a", 1, fps=0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a"]


def test_plot_options_writes_the_plots(run_dir, tmp_path, capsys):
    ev = tmp_path / "ev"
    run_eval(run_dir, episodes=3, out=ev)
    assert main(["plot-options", str(run_dir), "--eval", str(ev), "--episode", "1"]) == 0
    for name in ("option_timeline", "option_usage", "option_durations"):
        assert (run_dir / "plots" / f"{name}.png").stat().st_size > 5000
    assert main(["plot-options", str(run_dir), "--eval", str(ev), "--episode", "9"]) == 2
    (run_dir / "plots" / "NOTES.txt").write_text("mine")  # a user's file: kept, and named
    capsys.readouterr()
    assert main(["plot-options", str(run_dir), "--eval", str(ev), "--episode", "1"]) == 2
    err = capsys.readouterr().err
    assert "NOTES.txt" in err and "--overwrite" not in err and len(err.strip().splitlines()) == 1
    assert (run_dir / "plots" / "NOTES.txt").read_text() == "mine"
    (run_dir / "plots" / "NOTES.txt").unlink()
    rows = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert np.array(rows[0]["option_duration_hist"]).shape[0] == 2


def test_timeline_colours_walker_state_by_option(tmp_path):
    """The MJX Walker2d panels (torso height, forward velocity) from a synthetic trace."""
    t = np.arange(30)
    trace = {"episode": np.zeros(30, int), "step": t, "option": (t // 7) % 2,
             "beta": np.linspace(0, 1, 30), "option_terminated": (t % 7 == 6).astype(int),
             "reward": np.ones(30), "done": (t == 29).astype(int),
             "torso_height": 1.2 + 0.1 * np.sin(t), "forward_velocity": np.cos(t)}
    path = plot_timeline(trace, 0, 2, "walker2d", tmp_path / "tl.png")
    assert path.stat().st_size > 5000


def test_greedy_selector_picks_the_argmax_option():
    """--deterministic (a flag of the policy) with the learned softmax policy over options: the
    argmax option, and pi_Omega one-hot on it; the stochastic policy samples."""
    from oc_jax.core.networks import networks_for

    cfg = load(None, {"env": "probe_counter", "option_policy": "softmax", "num_options": 3,
                      "hidden_sizes": [8]})
    nets = networks_for(cfg, 1)
    params = nets.init(jax.random.PRNGKey(0), 2)
    obs = 3.0 * jax.random.normal(jax.random.PRNGKey(1), (256, 2))
    greedy = jnp.argmax(nets.option_logits(params, obs), -1)
    q, eps = nets.q(params, obs), jnp.float32(0.1)
    picked = make_policy(nets, True).choose(params, obs, q, eps, jax.random.PRNGKey(2))
    np.testing.assert_array_equal(picked, greedy)
    np.testing.assert_array_equal(make_policy(nets, True).probs(params, obs, q, eps),
                                  jax.nn.one_hot(greedy, 3))
    sampled = make_policy(nets).choose(params, obs, q, eps, jax.random.PRNGKey(2))
    assert (sampled != greedy).any()  # the stochastic policy does not always pick it


def test_pyflyt_eval_is_reproducible_and_draws_the_trajectory(tmp_path):
    """Host env (PyFlyt QuadX-Waypoints), an untrained agent: evaluate_host through the shared act /
    arrive, same seed -> same trace; positions and waypoints recorded; the 3-D trajectory plot."""
    pytest.importorskip("PyFlyt")
    import yaml

    from oc_jax.core.agent import Agent
    from oc_jax.core.config import to_dict
    from oc_jax.core.networks import networks_for
    from oc_jax.core.normalize import init_norm
    from oc_jax.report.agent import SavedAgent
    from oc_jax.report.eval_files import write_eval
    from oc_jax.report.evaluate import evaluate_host
    from oc_jax.report.render import render_episode

    cfg = load("configs/quadx_waypoints.yaml", {"hidden_sizes": [8]})
    nets = networks_for(cfg, 4)
    agent = SavedAgent(cfg, Agent(nets.init(jax.random.PRNGKey(0), 27), init_norm(27, 1), nets), 0,
                       {})
    a = evaluate_host(agent, episodes=2, seed=3)
    b = evaluate_host(agent, episodes=2, seed=3)
    np.testing.assert_array_equal(a.episode_return, b.episode_return)
    np.testing.assert_array_equal(a.option, b.option)
    assert a.physics["position"].shape[2] == 3 and a.physics["targets"].shape[2] == 3
    assert a.valid[:, 0].sum() == a.episode_length[0]
    np.testing.assert_allclose(a.reward[a.valid[:, 0], 0].sum(), a.episode_return[0], rtol=1e-4)
    run_dir = tmp_path / "run"
    (run_dir / "eval").mkdir(parents=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg)))
    write_eval(agent, a, run_dir / "eval", {"seed": 3, "deterministic": False})
    assert {"x", "y", "z"} <= set(read_trace(run_dir / "eval"))
    png = render_episode(run_dir, run_dir / "eval", 1)
    assert png.suffix == ".png" and png.stat().st_size > 5000


def test_plot_options_without_a_checkpoint_plots_training_only(run_dir, tmp_path):
    """A folder with metrics but no checkpoint (e.g. a sweep cell): the training plots, no timeline."""
    import shutil

    cell = tmp_path / "cell"
    cell.mkdir()
    for name in ("config.yaml", "metrics.jsonl"):
        shutil.copy(run_dir / name, cell / name)
    assert main(["plot-options", str(cell)]) == 0
    assert (cell / "plots" / "option_usage.png").is_file()
    assert not (cell / "plots" / "option_timeline.png").exists()
    assert main(["render", str(cell)]) == 2  # render needs an evaluation: the error is reported



def test_eval_in_another_env_checks_sizes_and_records_both(run_dir, tmp_path):
    """`--env`: an env with the same observation/action sizes is evaluated (eval.json names both);
    an unknown env or other sizes exit 2 before any folder is written."""
    for bad in ("nosuch_env", "quadx_waypoints"):  # quadx_waypoints: 27 obs / 4 actions, not 2 / 1
        assert main(["eval", str(run_dir), "--episodes", "2", "--env", bad,
                     "--out", str(tmp_path / bad)]) == 2
        assert not (tmp_path / bad).exists()
    out = tmp_path / "other"
    assert main(["eval", str(run_dir), "--episodes", "2", "--env", "probe_constant", "--out", str(out)]) == 0
    info = json.loads((out / "eval.json").read_text())
    assert (info["env"], info["trained_env"]) == ("probe_constant", "probe_counter")
    assert info["returns"] == [12.0, 12.0]  # reward 1 for episode_length 12 steps: the other env ran


def _gl_or_skip():
    from oc_jax.report.render import RenderError, gl_backend

    try:
        gl_backend()
    except RenderError as e:
        pytest.skip(f"no headless OpenGL backend on this machine: {e}")


def test_render_without_a_model_draws_the_option_timeline(run_dir, tmp_path):
    """An env with nothing else to show (the probe): `oc-jax render` draws the option timeline."""
    ev = tmp_path / "ev"
    assert main(["eval", str(run_dir), "--episodes", "2", "--out", str(ev)]) == 0
    assert main(["render", str(run_dir), "--eval", str(ev), "--episode", "1"]) == 0
    assert (ev / "episode1_timeline.png").stat().st_size > 5000
    assert main(["render", str(run_dir), "--eval", str(ev), "--out", str(tmp_path / "x.gif")]) == 2
    # its own figure again: refused without --overwrite, replaced with it (one rule, checked once)
    before = (ev / "episode1_timeline.png").stat().st_mtime_ns
    assert main(["render", str(run_dir), "--eval", str(ev), "--episode", "1"]) == 2
    assert main(["render", str(run_dir), "--eval", str(ev), "--episode", "1", "--overwrite"]) == 0
    assert (ev / "episode1_timeline.png").stat().st_mtime_ns != before
    assert folders.owns_file(ev / "episode1_timeline.png")


def test_the_default_env_evaluates_and_renders(tmp_path):
    """InvertedPendulum-v5 on the C engine (the default): eval records qpos through `Env.physics`
    (named quantities in trace.csv), render writes a GIF; --physics picks the engine (errors: exit
    2, one line, before any folder)."""
    run = make_run(tmp_path / "run", {"env": "InvertedPendulum-v5", "num_envs": 2,
                                      "horizon": 32, "num_minibatches": 2, "total_steps": 64})
    assert main(["eval", str(run), "--episodes", "2"]) == 0
    phys = np.load(run / "eval" / "physics.npz")
    assert phys["qpos"].shape[1:] == (2, 2) and phys["qvel"].shape[1:] == (2, 2)
    trace = read_trace(run / "eval")
    assert {"cart_position", "pole_angle"} <= set(trace)
    first = trace["step"] == 0
    np.testing.assert_allclose(trace["pole_angle"][first], phys["qpos"][0, :, 1], atol=1e-5)
    assert np.abs(phys["qpos"][0]).max() <= 0.01 + 1e-6  # reset noise U(-0.01, 0.01)
    assert json.loads((run / "eval" / "eval.json").read_text())["physics"] == "native"
    for bad in ("bogus", "native --env probe_constant"):
        argv = ["eval", str(run), "--episodes", "2", "--out", str(tmp_path / "bad"), "--physics",
                *bad.split()]
        assert main(argv) == 2
        assert not (tmp_path / "bad").exists()
    from oc_jax.envs.mjx_engine import MJXTaskEnv
    from oc_jax.report.agent import with_env

    on_mjx = with_env(load_agent(run), "InvertedPendulum-v5", "mjx")  # the other engine, same task
    assert isinstance(on_mjx.env.unwrapped, MJXTaskEnv) and on_mjx.config.physics == "mjx"
    _gl_or_skip()
    assert main(["render", str(run), "--size", "32", "24", "--max-frames", "3"]) == 0
    from PIL import Image

    im = Image.open(run / "eval" / "episode0.gif")
    assert im.size == (32, 24) and im.n_frames >= 1


@pytest.mark.slow
def test_eval_on_mjx_of_a_c_engine_run(tmp_path):
    """`oc-jax eval --physics mjx` of a C-engine run: the same task on MJX (compiles MJX)."""
    run = make_run(tmp_path / "run", {"env": "InvertedPendulum-v5", "num_envs": 2,
                                      "horizon": 32, "num_minibatches": 2, "total_steps": 64})
    assert main(["eval", str(run), "--episodes", "2", "--physics", "mjx"]) == 0
    info = json.loads((run / "eval" / "eval.json").read_text())
    assert info["physics"] == "mjx" and np.load(run / "eval" / "physics.npz")["qpos"].shape[2] == 2


def test_a_gymnasium_mujoco_env_on_the_host_records_and_renders(tmp_path):
    """gym:InvertedPendulum-v5 (host pool): the probe records qpos / qvel, the trace names the
    task's quantities, render draws the task's model."""
    import yaml

    from oc_jax.core.agent import Agent
    from oc_jax.core.config import to_dict
    from oc_jax.core.networks import networks_for
    from oc_jax.core.normalize import init_norm
    from oc_jax.report.agent import SavedAgent
    from oc_jax.report.eval_files import write_eval
    from oc_jax.report.evaluate import evaluate_host
    from oc_jax.report.render import render_episode

    cfg = load(None, {"env": "gym:InvertedPendulum-v5", "hidden_sizes": [8], "episode_length": 20,
                      "num_envs": 1, "horizon": 32, "num_minibatches": 1})
    nets = networks_for(cfg, 1)
    agent = SavedAgent(cfg, Agent(nets.init(jax.random.PRNGKey(0), 4), init_norm(4, 1), nets), 0,
                       {})
    a = evaluate_host(agent, episodes=2, seed=1)
    assert a.physics["qpos"].shape[1:] == (2, 2)
    run_dir = tmp_path / "run"
    (run_dir / "eval").mkdir(parents=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg)))
    write_eval(agent, a, run_dir / "eval", {"seed": 1, "deterministic": False})
    assert {"cart_position", "pole_angle"} <= set(read_trace(run_dir / "eval"))
    _gl_or_skip()
    gif = render_episode(run_dir, run_dir / "eval", 1, size=(32, 24), max_frames=2)
    assert gif.suffix == ".gif" and gif.stat().st_size > 0
