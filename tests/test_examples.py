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
    a, o = policy(np.zeros(policy.agent.env.observation_size), -1, jax.random.PRNGKey(0))
    assert a.shape == (policy.agent.env.action_size,) and 0 <= int(o) < policy.agent.config.num_options
    assert float(abs(a).max()) <= 1.0
