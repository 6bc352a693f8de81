"""Every code name the docs cite exists: `module.function` (and `module.Class.attr`, `Class.attr`)
in backticks in README.md and docs/*.md, and every `oc_jax/...py` / `tests/...py` / `experiments/...py`
path they name. Read from the source (AST), so a renamed or removed function fails here, not in a
reader's hands."""

import ast
import re
from functools import cache
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCS = sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]
FILE_EXT = {"yaml", "json", "csv", "md", "png", "py", "npz", "txt", "jsonl", "gif", "pdf", "sh", "gz",
            "toml", "mp4", "zip", "log", "html"}
# objects the docs name by variable: `agent.params` is an Agent's field, `config.x` a Config field
INSTANCES = {"agent": ("oc_jax.core.agent", "Agent"), "saved": ("oc_jax.report.agent", "SavedAgent"),
             "config": ("oc_jax.core.config", "Config"),
             "trainer": ("oc_jax.core.train", "Trainer")}


def _modules() -> dict[str, Path]:
    out = {}
    for p in (REPO / "oc_jax").rglob("*.py"):
        out[".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")] = p
    return out


MODULES = _modules()
SHORT: dict[str, list[str]] = {}
for _m in MODULES:
    SHORT.setdefault(_m.rsplit(".", 1)[-1], []).append(_m)


@cache
def _tree(module: str) -> ast.Module:
    return ast.parse(MODULES[module].read_text())


def _body_names(body: list[ast.stmt]) -> dict[str, ast.AST]:
    out: dict[str, ast.AST] = {}
    for n in body:
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out[n.name] = n
        elif isinstance(n, ast.Assign):
            out.update({t.id: n for t in n.targets if isinstance(t, ast.Name)})
        elif isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name):
            out[n.target.id] = n
        elif isinstance(n, (ast.Import, ast.ImportFrom)):
            out.update({(a.asname or a.name).split(".")[0]: n for a in n.names})
        elif isinstance(n, (ast.If, ast.Try)):
            out.update(_body_names(n.body))
    return out


def _class_names(cls: ast.ClassDef) -> set[str]:
    """Fields, methods and properties of a class, and of the closures a factory returns as its
    NamedTuple's fields (Trainer's init / iteration are functions of make_train)."""
    return set(_body_names(cls.body))


CLASSES: dict[str, list[tuple[str, ast.ClassDef]]] = {}
for _m in MODULES:
    for _n, _node in _body_names(_tree(_m).body).items():
        if isinstance(_node, ast.ClassDef):
            CLASSES.setdefault(_n, []).append((_m, _node))


def resolve(name: str) -> str | None:
    """None if the dotted code name exists, else why not; names that are not code refs pass."""
    parts = name.split(".")
    if parts[-1] in FILE_EXT:
        return None
    if parts[0] in INSTANCES and len(parts) == 2:
        mod, cls = INSTANCES[parts[0]]
        node = _body_names(_tree(mod).body)[cls]
        return None if parts[1] in _class_names(node) else f"{cls} has no {parts[1]}"
    if parts[0] == "oc_jax":
        k = max((k for k in range(1, len(parts) + 1) if ".".join(parts[:k]) in MODULES), default=0)
        if k == 0:
            return f"no module {name}"
        mod, rest = ".".join(parts[:k]), parts[k:]
    elif parts[0] in SHORT and len(SHORT[parts[0]]) == 1:
        mod, rest = SHORT[parts[0]][0], parts[1:]
    elif parts[0] in CLASSES and len(CLASSES[parts[0]]) == 1:
        mod, cls = CLASSES[parts[0]][0]
        return None if parts[1] in _class_names(cls) else f"{parts[0]} has no {parts[1]}"
    else:
        return None  # not a code name we know (a field path, a variable, an attribute)
    if not rest:
        return None
    names = _body_names(_tree(mod).body)
    if rest[0] not in names:
        return f"{mod} has no {rest[0]}"
    node = names[rest[0]]
    if len(rest) > 1 and isinstance(node, ast.ClassDef) and rest[1] not in _class_names(node):
        return f"{mod}.{rest[0]} has no {rest[1]}"
    return None


def _doc_refs():
    for f in DOCS:
        for i, line in enumerate(f.read_text().splitlines(), 1):
            for tok in re.findall(r"`([^`]+)`", line):
                for m in re.finditer(r"(?<![\w/.])((?:oc_jax\.)?[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)", tok):
                    yield f"{f.name}:{i}", "name", m.group(1)
            for p in re.findall(r"(?<![\w./])((?:oc_jax|tests|experiments|examples)/[\w/]+\.py)\b", line):
                yield f"{f.name}:{i}", "path", p


def test_the_resolver_tells_real_names_from_missing_ones():
    assert resolve("losses.q_u_target") is None and resolve("oc_jax.core.rollout.rollout") is None
    assert resolve("HostVecEnv.snapshot") is None and resolve("agent.params") is None
    assert resolve("losses.no_such_function") and resolve("oc_jax.core.nothing")
    assert resolve("HostVecEnv.no_such_method") and resolve("learner.sgd_steps")
    assert resolve("config.yaml") is None  # a file name, not code


def test_every_code_name_in_the_docs_exists():
    missing = []
    for where, kind, ref in _doc_refs():
        if kind == "path":
            if not (REPO / ref).is_file():
                missing.append(f"{where}: {ref} (no such file)")
        elif (why := resolve(ref)) is not None:
            missing.append(f"{where}: {ref} ({why})")
    assert not missing, "\n".join(missing)


def _experiment_commands():
    """`python -m experiments...` commands in the docs, results READMEs and the scripts themselves."""
    files = DOCS + sorted((REPO / "experiments").rglob("*.md")) + sorted(
        p for p in (REPO / "experiments").rglob("*") if p.suffix in (".py", ".sh"))
    for f in files:
        for i, line in enumerate(f.read_text().splitlines(), 1):
            for m in re.finditer(r"python3? -m (experiments(?:\.\w+)*)(\.<)?(?: (\w+))?", line):
                if not m.group(2):  # `experiments.studies.<name>`: a placeholder
                    yield f"{f.relative_to(REPO)}:{i}", m.group(1), m.group(3)


def test_every_experiments_command_names_a_module_or_benchmark():
    from experiments.bench.__main__ import BENCHMARKS

    seen, missing = 0, []
    for where, module, word in _experiment_commands():
        seen += 1
        path = REPO / module.replace(".", "/")
        if not (path.with_suffix(".py").is_file() or (path / "__main__.py").is_file()):
            missing.append(f"{where}: python -m {module} (no such module)")
        elif module == "experiments.bench" and word is not None and word not in BENCHMARKS:
            missing.append(f"{where}: python -m experiments.bench {word} (no such benchmark)")
    assert seen > 20 and not missing, "\n".join(missing)
    top = [p.name for p in (REPO / "experiments").glob("*.py")]
    assert top == ["__init__.py"], f"scripts live in experiments/<kind>/, not at the top: {top}"


def test_experiments_bench_lists_every_benchmark_module():
    from experiments.bench.__main__ import BENCHMARKS, main

    mods = {p.stem for p in (REPO / "experiments" / "bench").glob("*.py")} - {"__init__", "__main__"}
    assert set(BENCHMARKS) == mods
    assert main(["no_such_bench"]) == 2
