"""Every experiments entry point imports and answers `--help` with exit status 0.

An entry point is every module under experiments/ with a `__main__` block (found by walking the
tree, so a new one is checked without being listed here), every benchmark that
`python -m experiments.bench` dispatches to, and every sub-command named in a usage line's
`{a,b,...}` choices. One subprocess runs them all through `runpy` as `python -m NAME --help`
would (the module executed as `__main__`, `sys.argv` set), so a stale import at a module's top, or
a `--help` that starts work, fails here. Imports inside functions run only on some paths, so every
`from experiments... / oc_jax... import NAME` statement of experiments/ (found with `ast`) is also
resolved: the module imports and has NAME. The subprocess keeps jax's and XLA's process state out of
the test process and costs one interpreter start.
"""

import json
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

SCRIPT = r"""
import contextlib, io, json, re, runpy, sys, pathlib

def helps(argv):
    out = io.StringIO()
    sys.argv = [argv[0], *argv[1:], "--help"]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            runpy.run_module(argv[0], run_name="__main__", alter_sys=False)
            rc = 0
        except SystemExit as e:
            rc = 0 if e.code is None else e.code
        except BaseException as e:
            rc = f"{type(e).__name__}: {e}"
    return rc, out.getvalue()

def sub_commands(text):
    # the usage's positional {a,b,...} choices (an option's choices, --x {a,b}, are not commands)
    usage = text.split("\n\n")[0]
    usage = re.sub(r"\[\{[^}]*\} \.\.\.\]", "", re.sub(r"-[\w-]+ \{[^}]*\}", "", usage))
    m = re.search(r"\{([\w,-]+)\}", usage)
    return m.group(1).split(",") if m else []

mods = sorted(".".join(p.with_suffix("").parts) for p in pathlib.Path("experiments").rglob("*.py")
              if "__name__ == \"__main__\"" in p.read_text() and p.name not in ("__init__.py", "__main__.py"))
todo = [[m] for m in mods]
bench = pathlib.Path("experiments/bench/__main__.py")
if bench.is_file():
    todo.append(["experiments.bench"])
    from experiments.bench.__main__ import BENCHMARKS
    todo += [["experiments.bench", name] for name in BENCHMARKS]
results = {}
while todo:
    argv = todo.pop(0)
    rc, text = helps(argv)
    results[" ".join(argv)] = [rc, text[:300]]
    if rc == 0 and len(argv) == 1:
        todo += [[*argv, s] for s in sub_commands(text)]
# every import statement of experiments/, function-local ones included (run only on some paths)
import ast, importlib
imports = {}
for p in sorted(pathlib.Path("experiments").rglob("*.py")):
    for node in ast.walk(ast.parse(p.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module.split(".")[0] in (
                "experiments", "oc_jax"):
            for a in node.names:
                imports.setdefault(f"{node.module}:{a.name}", []).append(f"{p}:{node.lineno}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in ("experiments", "oc_jax"):
                    imports.setdefault(f"{a.name}:", []).append(f"{p}:{node.lineno}")
broken = {}
for key, where in imports.items():
    mod, name = key.split(":")
    try:
        m = importlib.import_module(mod)
        if name and not hasattr(m, name):
            importlib.import_module(f"{mod}.{name}")
    except Exception as e:
        broken[key] = f"{where[0]}: {type(e).__name__}: {e}"
print(json.dumps({"help": results, "imports": len(imports), "broken": broken}))
"""


def test_every_experiments_entry_point_answers_help_and_every_import_resolves():
    r = subprocess.run([sys.executable, "-c", SCRIPT], cwd=REPO, capture_output=True, text=True,
                       timeout=300, env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    results = out["help"]
    assert out["imports"] > 20 and not out["broken"], out["broken"]
    bad = {k: v for k, v in results.items() if v[0] != 0 or "usage" not in v[1].lower()}
    assert not bad, "\n".join(f"{k}: exit {v[0]}: {v[1]}" for k, v in bad.items())
    # the walk found the entry points (a broken walk must not pass vacuously)
    expected = {".".join(p.relative_to(REPO).with_suffix("").parts)
                for p in (REPO / "experiments").rglob("*.py")
                if re.search(r"__name__ == \"__main__\"", p.read_text())
                and p.name not in ("__init__.py", "__main__.py")}
    assert expected and expected <= set(results)
    assert "experiments.paper.figures" in results and "experiments.bench checkpoint" in results
