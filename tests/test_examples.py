"""examples/api.py runs end to end at tiny size: train -> evaluate -> load the policy and act."""

import importlib.util
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_api_example_trains_evaluates_and_loads_a_policy(tmp_path):
    spec = importlib.util.spec_from_file_location("api_example", ROOT / "examples" / "api.py")
    api = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(api)
    out = api.main(["--set", "env=probe_counter", "total_steps=128", "horizon=64", "num_envs=2",
                    "num_minibatches=2", "update_epochs=1", "hidden_sizes=[8]", "episode_length=16",
                    "--out", str(tmp_path / "run"), "--episodes", "2"])
    run = tmp_path / "run"
    assert (run / "metrics.jsonl").is_file() and (run / "eval" / "eval.json").is_file()
    assert out["eval"]["episodes"] == 2 and np.isfinite(out["episode_return"])
    import jax

    policy = out["policy"]
    agent = policy.saved.agent
    a, o = policy(np.zeros(agent.observation_size), -1, jax.random.PRNGKey(0))
    assert a.shape == (agent.action_size,) and 0 <= int(o) < policy.saved.config.num_options
    assert float(abs(a).max()) <= 1.0


def test_api_md_loads_an_agent_and_acts_in_under_10_lines(tmp_path):
    """docs/api.md's "Load an agent and act with it" block, run on a committed run folder: fewer than
    10 lines of code, and the loop acts (options in range, actions finite)."""
    import shutil

    text = (ROOT / "docs" / "api.md").read_text()
    block = text.split("## Load an agent and act with it", 1)[1].split("```python\n", 1)[1]
    block = block.split("```", 1)[0]
    lines = [ln for ln in block.splitlines() if ln.strip()]
    assert len(lines) < 10, lines
    run = tmp_path / "h"
    shutil.copytree(ROOT / "tests" / "data" / "main_2fb91cc_native_run", run)
    ns: dict = {}
    exec(block.replace('"runs/h"', repr(str(run))).replace("range(200)", "range(5)"), ns)
    assert 0 <= int(ns["option"][0]) < 2 and np.isfinite(np.asarray(ns["action"])).all()
