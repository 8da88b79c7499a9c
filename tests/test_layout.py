"""The package's shape: imports run one way (compile_options, rotations -> chain -> kinematics -> collision -> metrics ->
solvers -> implicit, analytic -> multistart -> control, distributed -> stream -> reach -> dispatch -> cli), no cycles, no module imports another's private names, and no
module is over 400 lines (one concept per file)."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1] / "jaxik"

#: floor of each top-level part; a module may import its own floor or lower ones
FLOORS = {"compile_options": 0, "cache": 0, "memo": 0, "rotations": 0, "transforms": 0, "joints": 1, "dh": 1, "chain": 1, "urdf": 1, "urdf_tree": 1, "assemble": 1, "floating": 1,
          "robots": 1, "kinematics": 2, "com": 2, "collision": 2.5, "kdtree": 3, "metrics": 3, "solvers": 4,
          "implicit": 4.5, "analytic": 4.5, "multistart": 5, "control": 5.5,
          "distributed": 5.5, "stream": 5.6, "reach": 5.65, "dispatch": 5.7, "cli": 6, "": 7}


def _modules():
    mods = {}
    for p in ROOT.rglob("*.py"):
        parts = ["jaxik"] + list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts[-1] == "__main__":
            continue
        mods[".".join(parts)] = p
    return mods


def _imports(mods):
    """(module, imported module, imported name) for every jaxik import."""
    out = []
    for m, p in mods.items():
        pkg = m if p.name == "__init__.py" else m.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.split(".")[:len(pkg.split(".")) - node.level + 1]
                    tgt = ".".join(base + ([node.module] if node.module else []))
                else:
                    tgt = node.module or ""
                if tgt.split(".")[0] != "jaxik":
                    continue
                for a in node.names:
                    full = f"{tgt}.{a.name}"
                    out.append((m, full if full in mods else tgt, a.name))
            elif isinstance(node, ast.Import):
                out.extend((m, a.name, "") for a in node.names if a.name.startswith("jaxik"))
    return out


def _floor(mod):
    part = mod.split(".")[1] if "." in mod else ""
    return FLOORS[part]


def test_imports_run_one_way_without_private_names():
    mods = _modules()
    assert "jaxik.multistart.engine" in mods and "jaxik.solvers.driver" in mods
    bad_floor, private = [], []
    for m, t, name in _imports(mods):
        if t in mods and not m.startswith(t + ".") and _floor(t) > _floor(m):
            bad_floor.append((m, t))
        if name.startswith("_") and name != "__future__":
            private.append((m, t, name))
    assert not bad_floor, bad_floor
    assert not private, private


def test_no_import_cycles():
    mods = _modules()
    edges = {m: set() for m in mods}
    for m, t, _ in _imports(mods):
        if t in mods and t != m and not m.startswith(t + "."):
            edges[m].add(t)
    state, cycles = {}, []

    def visit(u, stack):
        state[u] = 1
        stack.append(u)
        for v in edges[u]:
            if state.get(v) == 1:
                cycles.append(stack[stack.index(v):] + [v])
            elif not state.get(v):
                visit(v, stack)
        stack.pop()
        state[u] = 2

    for m in mods:
        if not state.get(m):
            visit(m, [])
    assert not cycles, cycles[:3]


def test_modules_are_at_most_400_lines():
    long = {str(p.relative_to(ROOT)): n for p in ROOT.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 400}
    assert not long, long
