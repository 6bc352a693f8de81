"""The agent as a value (oc_jax/core/agent.py) and its one checkpoint part (oc_jax/run/checkpoint.py):
runs written before the agent part existed still load and evaluate to the returns they evaluated to
then; a new run's agent loads and evaluates without any training code; the policy's deterministic
flag; acting outside the compiled rollout."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_jax.core.agent import act_once, make_policy
from oc_jax.core.config import load
from oc_jax.report.agent import load_agent
from oc_jax.report.evaluate import run_eval

# Run folders written by `oc-jax train` at commit 2fb91cc (before checkpoints had an agent part) and
# at 28901ac (the agent part beside the driver's whole state, before the one schema), with what that
# commit's `oc-jax eval` wrote of them (the same commands at both):
#   native_run: --set env=InvertedPendulum-v5 num_envs=2 horizon=64 num_minibatches=2 total_steps=128
#               episode_length=30 hidden_sizes=[8] normalize_obs=true --seeds 2
#               eval --agent 1 --episodes 3 --seed 4 [--deterministic]
#   host_run:   --set env=gym:Pendulum-v1 num_envs=2 horizon=64 num_minibatches=2 total_steps=128
#               episode_length=20 hidden_sizes=[8] normalize_obs=true;  eval --episodes 2 --seed 5
DATA = Path(__file__).parent / "data"
REPO = Path(__file__).parent.parent
# Bit for bit only where they were evaluated: jax 0.10.2 on an x86-64 CPU (the AVX2 cap); another
# jax release rounds the last bits differently, so there the numbers must agree to float32 noise.
EXACT = jax.__version__ == "0.10.2"


def _same(got, want):
    """Equal (EXACT), else equal in structure with every number within 1e-4 (relative)."""
    if EXACT:
        return got == want
    g, w = jax.tree.leaves(got), jax.tree.leaves(want)
    return (jax.tree.structure(got) == jax.tree.structure(want)
            and np.allclose(np.asarray(g, float), np.asarray(w, float), rtol=1e-4, atol=1e-6))


RELEASES = ["2fb91cc", "28901ac"]


def _copy(name, tmp_path, commit="2fb91cc"):
    run = tmp_path / name
    shutil.copytree(DATA / f"main_{commit}_{name}", run)
    return run


@pytest.mark.parametrize("commit", RELEASES)
@pytest.mark.parametrize("deterministic", [False, True])
def test_a_run_written_by_an_earlier_release_evaluates_as_it_did(tmp_path, deterministic, commit):
    """The device driver's checkpoint (2 seeds, the C engine): seed 1's agent, the same returns, the
    same options and betas step by step (stochastic: the trace of that commit)."""
    run = _copy("native_run", tmp_path, commit)
    mode = "deterministic" if deterministic else "stochastic"
    want = json.loads((run / f"eval_{mode}.json").read_text())
    got = run_eval(run, episodes=3, deterministic=deterministic, seed=4, agent_seed=1,
                   out=tmp_path / "ev")
    assert got["lengths"] == want["lengths"]
    assert _same(got["returns"], want["returns"]) and _same(got["option_stats"], want["option_stats"])
    if not deterministic and EXACT:
        with open(run / "trace_stochastic.csv") as f:
            old_rows = [r.split(",")[:7] for r in f.read().splitlines()]
        with open(tmp_path / "ev" / "trace.csv") as f:
            new_rows = [r.split(",")[:7] for r in f.read().splitlines()]
        assert new_rows == old_rows  # episode, step, option, beta, terminated, reward, done


@pytest.mark.parametrize("commit", RELEASES)
def test_a_host_run_written_by_an_earlier_release_evaluates_as_it_did(tmp_path, commit):
    run = _copy("host_run", tmp_path, commit)
    want = json.loads((run / "eval_stochastic.json").read_text())
    got = run_eval(run, episodes=2, seed=5, out=tmp_path / "ev")
    assert _same(got["returns"], want["returns"]) and _same(got["option_stats"], want["option_stats"])


def test_loading_and_evaluating_imports_no_training_code(tmp_path):
    """A new run's checkpoint has the agent part; `run_eval` reads it with no training code: no
    `make_train`, no host program, no learner (checked in a fresh interpreter)."""
    from test_evaluate import make_run

    run = make_run(tmp_path / "run", {"normalize_obs": True})
    assert (next((run / "checkpoints").iterdir()) / "agent").is_dir()
    code = (f"import sys, json; from oc_jax.report.evaluate import run_eval; "
            f"s = run_eval({str(run)!r}, episodes=2, agent_seed=1, out={str(tmp_path / 'ev')!r}); "
            "bad = [m for m in ('oc_jax.core.train', 'oc_jax.core.learner', 'oc_jax.run.host_train',"
            " 'oc_jax.run.drivers', 'oc_jax.run.loop') if m in sys.modules]; "
            "print(json.dumps({'bad': bad, 'returns': s['returns']}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["bad"] == [] and len(res["returns"]) == 2
    a = load_agent(run, 1)
    assert a.agent.option_width == 2 and a.agent.observation_size == 2 and a.agent.action_size == 1


def test_the_policy_is_deterministic_by_flag_and_acts_outside_the_rollout():
    """make_policy(nets, True): the mean action of the running option, the greedy option; act_once
    (the api.md loop) keeps an option until beta fires and picks one where none runs."""
    from oc_jax.core.agent import Agent
    from oc_jax.core.networks import networks_for
    from oc_jax.core.normalize import init_norm

    cfg = load(None, {"env": "probe_counter", "num_options": 3, "hidden_sizes": [8]})
    nets = networks_for(cfg, 2)
    params = nets.init(jax.random.PRNGKey(0), 4)
    obs = jax.random.normal(jax.random.PRNGKey(1), (64, 4))
    option = jnp.arange(64) % 3
    mean, _ = nets.pi(params, obs)
    a, _ = make_policy(nets, True).act(params, obs, option, jax.random.PRNGKey(2))
    np.testing.assert_array_equal(a, mean[jnp.arange(64), option])
    s, _ = make_policy(nets).act(params, obs, option, jax.random.PRNGKey(2))
    assert not np.allclose(s, a)
    q = nets.q(params, obs)
    g = make_policy(nets, True).choose(params, obs, q, jnp.float32(0.5), jax.random.PRNGKey(3))
    np.testing.assert_array_equal(g, jnp.argmax(q, -1))
    agent = Agent(params, init_norm(4, 1), nets)
    hp = cfg.hparams()
    action, picked = act_once(agent, hp, obs, -jnp.ones(64, jnp.int32), jax.random.PRNGKey(4))
    np.testing.assert_array_equal(picked, jnp.argmax(q, -1))  # normalize_obs off: obs as is
    assert action.shape == (64, 2)
