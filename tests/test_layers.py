"""The host package's layers: imports point one way, and no module imports itself back through others.

Every ``import``/``from ... import`` of a host module is counted, also those inside functions (a late import
hides a cycle from Python, not from this test).  The layers, lowest first::

    host (STATE_ORDER), host.errors     facts every layer shares
    host.firmware                       the one reader of firmware/src
    host.model                          models, the Lagrangian derivation, the equations of motion
    host.gains, host.link, host.sim_plant       design / board I/O / the simulated board
    host.analysis, host.identify, host.gen_docs stability and reproduction / identification / doc generation
    host.commission                     the guided commissioning procedure (uses all of the above)
    host.cli                            the subcommands
    host.bench                          the command line's parser and dispatch
    host.__main__                       ``python -m host``

A module may import a lower layer, or a module of its own package (host.link.session -> host.link.client);
never a higher layer or a sibling package of its own layer (host.link must not import host.sim_plant).
"""
import ast
import collections
from pathlib import Path

HOST = Path(__file__).resolve().parent.parent / "host"

LAYERS = [
    ("host", "host.errors"),
    ("host.firmware",),
    ("host.model",),
    ("host.gains", "host.link", "host.sim_plant"),
    ("host.analysis", "host.identify", "host.gen_docs"),
    ("host.commission",),
    ("host.cli",),
    ("host.bench",),
    ("host.__main__",),
]


def _modules() -> dict[str, Path]:
    out = {}
    for p in HOST.rglob("*.py"):
        parts = list(p.relative_to(HOST.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(mods: dict[str, Path]) -> dict[str, set[str]]:
    graph = collections.defaultdict(set)
    for name, path in mods.items():
        pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                graph[name] |= {a.name for a in node.names if a.name.split(".")[0] == "host"}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                if base.split(".")[0] != "host":
                    continue
                for a in node.names:
                    full = f"{base}.{a.name}"
                    graph[name].add(full if full in mods else base)
        graph[name].discard(name)
    return graph


def _group(module: str) -> tuple[int, str]:
    """(layer index, the layer entry the module belongs to)."""
    best = None
    for i, entries in enumerate(LAYERS):
        for e in entries:
            if module == e or module.startswith(e + "."):
                if best is None or len(e) > len(best[1]):
                    best = (i, e)
    assert best is not None, f"{module} is in no layer: add it to LAYERS in tests/test_layers.py"
    return best


def test_every_module_has_a_layer_and_imports_point_down():
    mods = _modules()
    bad = []
    for src, targets in _imports(mods).items():
        ls, gs = _group(src)
        for dst in targets:
            ld, gd = _group(dst)
            if gs == gd and gs != "host":
                continue                   # within one package
            if not ld < ls:
                bad.append(f"{src} (layer {ls}) imports {dst} (layer {ld})")
    assert not bad, "imports against the layers:\n" + "\n".join(sorted(bad))


def test_no_import_cycles():
    graph = _imports(_modules())
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
