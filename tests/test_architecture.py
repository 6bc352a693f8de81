"""The package's import structure, read from the source (AST, nothing imported): no import cycle
and no private name used across modules (in oc_jax/ and experiments/ together), the arrows of the
layering (core <- run <- cli; report reads what runs wrote; run never imports report; oc_jax never
imports experiments), and a reason at every function-local import of oc_jax/."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "oc_jax"
PACKAGES = ("oc_jax", "experiments")  # the import graph's packages


def _modules(package: str = "oc_jax") -> dict[str, Path]:
    out = {}
    for p in (ROOT.parent / package).rglob("*.py"):
        name = ".".join(p.relative_to(ROOT.parent).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = p
    return out


MODULES = _modules()  # oc_jax's
ALL_MODULES = {**MODULES, **_modules("experiments")}  # and experiments'


def _imports(name: str) -> list[tuple[str, str | None, int]]:
    """(target module, imported name or None, line) of every oc_jax or experiments import in module
    `name`, module-level and function-local alike."""
    path = ALL_MODULES[name]
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            if base.split(".")[0] not in PACKAGES:
                continue
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.append((sub, None, node.lineno) if sub in ALL_MODULES else (base, a.name, node.lineno))
        elif isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names if a.name.split(".")[0] in PACKAGES]
    return out


def _graph() -> dict[str, set[str]]:
    return {m: {t for t, _, _ in _imports(m) if t != m and t in ALL_MODULES} for m in ALL_MODULES}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of the graph (as a path a -> ... -> a), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state and (found := visit(t)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_cycle_finder_finds_cycles():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None
    assert len(MODULES) > 30 and "oc_jax.core.rollout" in MODULES
    assert "experiments.paper.figures" in ALL_MODULES and "experiments.paper.figures" not in MODULES
    assert "oc_jax.run.folders" in _graph()["experiments.paper.figures"]


def test_no_import_cycle():
    """Function-local imports count too: a late import hides a cycle, it does not remove it."""
    assert _cycle(_graph()) is None, " -> ".join(_cycle(_graph()))


def test_no_private_name_imported_across_modules():
    """In oc_jax/ and experiments/: no `from m import _name`, and no `m._name` on an imported module."""
    bad = []
    for m in ALL_MODULES:
        aliases = {}
        for t, n, line in _imports(m):
            if n is not None and n.startswith("_") and t != m:
                bad.append(f"{m}:{line} imports {t}.{n}")
        tree = ast.parse(ALL_MODULES[m].read_text())
        for node in ast.walk(tree):  # `import oc_jax.x as y` / `from oc_jax import x`, then y._name
            if isinstance(node, ast.Import):
                aliases.update({a.asname or a.name: a.name for a in node.names if a.name in ALL_MODULES})
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(PACKAGES):
                aliases.update({a.asname or a.name: f"{node.module}.{a.name}" for a in node.names
                                if f"{node.module}.{a.name}" in ALL_MODULES})
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                bad.append(f"{m}:{node.lineno} uses {aliases[node.value.id]}.{node.attr}")
    assert not bad, "\n".join(bad)


def _defined(module: str) -> tuple[set[str], set[str]]:
    """(names a module defines at top level -- def, class, assignment, also under if/try/with --,
    names it imports there)."""
    defined, imported = set(), set()
    stack = list(ast.parse(ALL_MODULES[module].read_text()).body)
    while stack:
        x = stack.pop()
        if isinstance(x, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defined.add(x.name)
        elif isinstance(x, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            for t in x.targets if isinstance(x, ast.Assign) else [x.target]:
                defined |= {e.id for e in ast.walk(t) if isinstance(e, ast.Name)}
        elif isinstance(x, (ast.Import, ast.ImportFrom)):
            imported |= {a.asname or a.name.split(".")[0] for a in x.names}
        elif isinstance(x, (ast.If, ast.Try, ast.With)):
            stack += [*x.body, *getattr(x, "orelse", []), *getattr(x, "finalbody", []),
                      *(s for h in getattr(x, "handlers", []) for s in h.body)]
    return defined, imported


def test_the_definition_finder_tells_defined_from_imported_names():
    defined, imported = _defined("oc_jax.run.sweep_folder")
    assert {"read_spec", "write_spec"} <= defined and "SWEEP_FILE" in imported - defined
    assert "run_sweep" in _defined("oc_jax.run.sweep")[0]


def test_every_name_is_imported_from_the_module_that_defines_it():
    """No module is a facade: `from oc_jax.x.y import name` (in oc_jax/ and experiments/) names the
    module that defines `name`, not one that imports it from elsewhere (a re-export hides the
    owner and drifts). A package's __init__ (`oc_jax.envs`: its public names) may re-export."""
    bad = []
    for m in ALL_MODULES:
        uses = [(t, n, line, True) for t, n, line in _imports(m) if n is not None]
        # `y.name`: only a name y imports counts (a local variable may shadow y: no scopes here)
        uses += [(t, n, line, False) for t, n, line in _module_attributes(m)
                 if f"{t}.{n}" not in ALL_MODULES]
        for t, n, line, imported_by_name in uses:
            if t not in ALL_MODULES or ALL_MODULES[t].name == "__init__.py":
                continue
            defined, imported = _defined(t)
            if n not in defined and (imported_by_name or n in imported):
                bad.append(f"{m}:{line} uses {t}.{n}"
                           + (f", which {t} imports from elsewhere" if n in imported else " (not there)"))
    assert not bad, "\n".join(bad)


def _module_attributes(m: str) -> list[tuple[str, str, int]]:
    """(module, attribute, line) of every `y.name` in module m where y is an imported package
    module (`import oc_jax.x as y`, `from oc_jax.run import sweep as y`)."""
    tree = ast.parse(ALL_MODULES[m].read_text())
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            aliases.update({a.asname: a.name for a in node.names if a.asname and a.name in ALL_MODULES})
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(PACKAGES):
            aliases.update({a.asname or a.name: f"{node.module}.{a.name}" for a in node.names
                            if f"{node.module}.{a.name}" in ALL_MODULES})
    return [(aliases[n.value.id], n.attr, n.lineno) for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id in aliases]


def test_core_imports_no_shell():
    """The functional core (core/, envs/) imports nothing from run/, report/ or the CLI."""
    bad = [f"{m} -> {t}" for m, ts in _graph().items() if m.startswith(("oc_jax.core", "oc_jax.envs"))
           for t in ts if t.startswith(("oc_jax.run", "oc_jax.report", "oc_jax.cli"))]
    assert not bad, bad


def test_oc_jax_imports_no_experiments():
    """The package stands alone: experiments/ builds on oc_jax/, never the other way."""
    bad = [f"{m} -> {t}" for m, ts in _graph().items() if m.startswith("oc_jax")
           for t in ts if t.startswith("experiments")]
    assert not bad, bad


def test_run_does_not_import_report():
    """Nothing in run/ (the shell) imports report/ (reading results), module-level or local."""
    bad = [f"{m} -> {t}" for m, ts in _graph().items() if m.startswith("oc_jax.run")
           for t in ts if t.startswith("oc_jax.report")]
    assert not bad, bad


WHY_LOCAL = ("# start-up:", "# optional:")


def _local_imports() -> list[tuple[str, int, str]]:
    """(module, line, source line) of every import inside a function of the package."""
    out = []
    for m, path in MODULES.items():
        text = path.read_text()
        lines = text.splitlines()
        for fn in ast.walk(ast.parse(text)):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out += [(m, n.lineno, lines[n.lineno - 1]) for n in ast.walk(fn)
                        if isinstance(n, (ast.Import, ast.ImportFrom))]
    return sorted(set(out))


def test_every_function_local_import_says_why_it_is_local():
    """An import inside a function is there for start-up time (a heavy module that only some
    commands need: jax before the arguments parse, matplotlib, orbax, MuJoCo, brax, gymnasium) or
    because the dependency is optional (PyFlyt, tensorboardX, imageio); its line says which."""
    local = _local_imports()
    bad = [f"{m}:{line}: {src.strip()}" for m, line, src in local if not any(w in src for w in WHY_LOCAL)]
    assert local and not bad, "\n".join(bad)


# --- one writer module -----------------------------------------------------------------------------
WRITER = ROOT / "run" / "folders.py"  # the one module that writes files (ownership manifests)
EXPERIMENTS = ROOT.parent / "experiments"
_SAVES = {"save", "savez", "savez_compressed", "savetxt"}  # numpy's writers
_WRITE_METHODS = {"savefig", "write_text", "write_bytes", "rename", "tofile"}
_MOVES = {("os", "rename"), ("os", "replace"), ("os", "renames"), ("shutil", "move"),
          ("shutil", "copy"), ("shutil", "copy2"), ("shutil", "copyfile"), ("shutil", "copytree")}


def _writes_mode(call: ast.Call, mode_at: int) -> bool:
    """`open`'s mode argument (position `mode_at` or `mode=`) writes, or cannot be read."""
    mode = call.args[mode_at] if len(call.args) > mode_at else next(
        (k.value for k in call.keywords if k.arg == "mode"), None)
    if mode is None:
        return False
    if not (isinstance(mode, ast.Constant) and isinstance(mode.value, str)):
        return True
    return any(c in mode.value for c in "wax+")


def bare_writes(source: str) -> list[tuple[int, str]]:
    """(line, what) of every file write in `source` that bypasses the writer module: `open` in a
    writing mode (builtin or `Path.open`), matplotlib's `savefig`, numpy's `save*`, `Path.write_*`,
    renames and moves (`os.rename/replace`, `Path.rename`, `Path.replace(target)`, `shutil`)."""
    out = []
    for n in ast.walk(ast.parse(source)):
        if not isinstance(n, ast.Call):
            continue
        f = n.func
        if isinstance(f, ast.Name) and f.id == "open" and _writes_mode(n, 1):
            out.append((n.lineno, "open(..., write mode)"))
        elif isinstance(f, ast.Attribute):
            owner = f.value.id if isinstance(f.value, ast.Name) else None
            if owner == "folders":  # the writer module's own functions
                continue
            if f.attr == "open" and owner not in ("os", "gzip", "tarfile", "zipfile") and _writes_mode(n, 0):
                out.append((n.lineno, ".open(write mode)"))
            elif f.attr in _WRITE_METHODS:
                out.append((n.lineno, f".{f.attr}()"))
            elif owner in ("np", "numpy") and f.attr in _SAVES:
                out.append((n.lineno, f"np.{f.attr}()"))
            elif (owner, f.attr) in _MOVES:
                out.append((n.lineno, f"{owner}.{f.attr}()"))
            elif f.attr == "replace" and len(n.args) == 1 and not n.keywords:  # Path.replace(target)
                out.append((n.lineno, ".replace(target)"))
    return out


def test_the_write_finder_finds_writes():
    src = ("open(p, 'w')\nopen(p, mode='ab')\nopen(p, m)\np.open('w')\nfig.savefig(p)\n"
           "np.save(p, a)\nnp.savez_compressed(p, a=a)\np.write_text(t)\nos.replace(a, b)\n"
           "p.rename(q)\np.replace(q)\nshutil.copy(a, b)\n")
    assert len(bare_writes(src)) == 12
    assert bare_writes("open(p)\nopen(p, 'rb')\ns.replace('a', 'b')\nc.replace(x=1)\n"
                       "os.open(p, os.O_RDONLY)\np.read_text()\n") == []


def test_every_file_write_goes_through_the_writer_module():
    """Only oc_jax/run/folders.py writes files, in oc_jax/ and experiments/: everything else calls
    its writers (`write_text`, `open_output`, `save_figure`, `save_npz`, `TrackedFile`,
    `atomic_file`), which record each file in its folder's manifest and never replace a file
    oc-jax did not write."""
    files = [p for p in (*ROOT.rglob("*.py"), *EXPERIMENTS.rglob("*.py")) if p != WRITER]
    bad = [f"{p.relative_to(ROOT.parent)}:{line}: {what}" for p in sorted(files)
           for line, what in bare_writes(p.read_text())]
    assert len(files) > 40 and not bad, "\n".join(bad)


def test_the_config_imports_no_env_module():
    """oc_jax.core.config is data: importing it loads no env module (which envs exist, and the
    physics they run on, is oc_jax/envs/registry.py's to check). Run in a fresh interpreter."""
    import subprocess
    import sys

    code = "import oc_jax.core.config, sys; print([m for m in sys.modules if m.startswith('oc_jax.envs')])"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       cwd=ROOT.parent, env={**__import__("os").environ, "PYTHONPATH": str(ROOT.parent)})
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "[]", r.stdout
