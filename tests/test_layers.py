"""The host package's layers: imports point one way, and no module imports itself back through others.

Every ``import``/``from ... import`` of a host module is counted, also those inside functions (a late import
hides a cycle from Python, not from this test).  The layers, lowest first::

    host (STATE_ORDER), host.errors,    facts every layer shares; the user's cache directory
      host.cache
    host.native                         the C kernels of the hot loops, compiled into that cache on first use
    host.firmware                       the one reader of firmware/src
    host.model                          models, the Lagrangian derivation, the equations of motion
    host.design                         the design's concepts: state feedback, observer, catch, recovery check,
                                        the firmware's parameter values (one module each)
    host.gains, host.link               design / the transport (the protocol's codec, the client, the ports)
    host.files                          file formats: logs, parameter files, a log's plot (a log's columns are
                                        the protocol's fields: host.link.protocol)
    host.sim_plant, host.simulation,    the simulated board (it speaks the protocol) / the simulated person and
      host.procedures                   the lockstep port / procedures on a board (session, supervised run,
                                        experiment, calibration, upload: host.link and host.files)
    host.analysis, host.identify, host.gen_docs stability and reproduction / identification / doc generation
    host.commission, host.server        the guided commissioning procedure; the port owner and its dashboard
    host.cli                            the subcommands
    host.bench                          the command line's parser and dispatch
    host.__main__, host.command_reference   ``python -m host``; docs/commands.md from the parser

A module may import a lower layer, or a module of its own package (host.procedures.excite ->
host.procedures.session); never a higher layer or a sibling package of its own layer (host.link must not import
host.gains, host.procedures must not import host.sim_plant).

Inside a package split by concept (:data:`PACKAGE_ORDER`) the modules are in layers too: each imports only the
modules listed before it (a new module there gets its place in the list).
"""

import ast
import collections
from pathlib import Path

HOST = Path(__file__).resolve().parent.parent / "host"

LAYERS = [
    ("host", "host.errors", "host.cache"),
    ("host.native",),
    ("host.firmware",),
    ("host.model",),
    ("host.design",),
    ("host.gains", "host.link"),
    ("host.files",),
    ("host.sim_plant", "host.simulation", "host.procedures"),
    ("host.analysis", "host.identify", "host.gen_docs"),
    ("host.commission", "host.server"),
    ("host.cli",),
    ("host.bench",),
    ("host.__main__", "host.command_reference"),
]

# Lowest first: a module imports only those before it (and the package's __init__ nothing of its own).
PACKAGE_ORDER = {
    "host.design": ["methods", "poles", "state_feedback", "observer", "catch", "record", "recovery", "firmware_params"],
    # lagrangian only re-exports model_file .. cache (for importers outside host.model)
    "host.model": [
        "numbers",
        "limits",
        "model_file",
        "derivation",
        "equilibria",
        "cache",
        "lagrangian",
        "dynamics",
        "plant_kernel",
        "plant",
        "catalog",
    ],
}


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
                continue  # within one package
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
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n) :] + [n]))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_modules_inside_a_split_package_import_down():
    mods = _modules()
    graph = _imports(mods)
    bad = []
    for pkg, order in PACKAGE_ORDER.items():
        own = {m for m in mods if m.startswith(pkg + ".")}
        assert own == {f"{pkg}.{m}" for m in order}, (
            f"{pkg}'s modules and PACKAGE_ORDER differ: {sorted(own ^ {f'{pkg}.{m}' for m in order})}"
        )
        rank = {f"{pkg}.{m}": i for i, m in enumerate(order)}
        for src in [pkg, *own]:
            for dst in graph.get(src, ()):
                if dst == pkg or dst in rank:
                    if src == pkg or dst == pkg or not rank[dst] < rank[src]:
                        bad.append(f"{src} imports {dst}")
    assert not bad, "imports against PACKAGE_ORDER:\n" + "\n".join(sorted(bad))
