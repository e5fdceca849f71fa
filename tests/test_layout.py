"""The package layout reads as the pipeline, and its imports go one way (docs/layout.md).

Every import of a package module by another, lazy ones inside functions included, is an arrow.
Folders are layers: a module may import its own folder and the layers before it, never after:

    model  <-  simulation  <-  store  <-  analysis  <-  sweep  <-  __main__
                                   tools (model, simulation, analysis) <-'

Kernels (``model/``) import nothing of the package outside ``model/`` and nothing but numpy
and numba beside the standard library (and, lazily, the optional FMM library fmm3dpy). There
is no cycle. Run this file as a script to print the graph:
``python tests/test_layout.py [PACKAGE_DIR]``.
"""
import ast
import os
import sys

PACKAGE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "filsed_mpi")

#: The layers, in order; ``top`` is the package's own ``__init__``/``__main__``.
LAYERS = {"model": 0, "simulation": 1, "store": 2, "analysis": 3, "sweep": 4, "tools": 4,
          "top": 5}
#: Exceptions to "any lower layer": who may not import whom although the order allows it.
FORBIDDEN = {("tools", "sweep"), ("tools", "store")}
#: Arrows left out of the cycle check: the package's ``__getattr__`` loads ``api`` lazily, on
#: the first use of ``filsed_mpi.simulate``, when the package itself is long loaded.
LAZY_EXPORTS = {("filsed_mpi", "filsed_mpi.api")}
#: Third-party packages a kernel may use. fmm3dpy (the optional extra ``fast``) and finufft
#: (extra ``periodic``, model/ewald.py) only lazily,
#: inside model/summation.py's FMM path: model/ still runs on numpy and numba alone.
KERNEL_LIBRARIES = {"numpy", "numba", "fmm3dpy", "finufft"}


def modules(root=PACKAGE):
    """``{dotted name: path}`` of every module under ``root`` (``filsed_mpi.x.y``)."""
    found = {}
    base = os.path.basename(root)
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for name in files:
            if name.endswith(".py"):
                relative = os.path.relpath(os.path.join(folder, name), root)[:-3].split(os.sep)
                if relative[-1] == "__init__":
                    relative = relative[:-1]
                found[".".join([base] + relative)] = os.path.join(folder, name)
    return found


def _resolve(module, path, node, known):
    """Package modules named by one ``import``/``from`` node of ``module``."""
    package = module if path.endswith("__init__.py") else module.rsplit(".", 1)[0]
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    elif node.level == 0:
        names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
    else:
        parts = package.split(".")
        base = ".".join(parts[:len(parts) - node.level + 1])
        target = f"{base}.{node.module}" if node.module else base
        names = [target] + [f"{target}.{alias.name}" for alias in node.names]
    out = set()
    for name in names:
        while name and name not in known:
            name = name.rsplit(".", 1)[0] if "." in name else ""
        if name and name != module:
            out.add(name)
    return out


def _third_party(tree):
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names)


def import_graph(root=PACKAGE):
    """``(arrows, libraries)``: ``{module: {imported package modules}}`` (every import, lazy
    ones included; importing ``a.b`` does not count as importing the package ``a``) and
    ``{module: third-party top-level names}``."""
    known = modules(root)
    arrows, libraries = {}, {}
    for module, path in known.items():
        with open(path) as handle:
            tree = ast.parse(handle.read(), path)
        targets = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                targets |= _resolve(module, path, node, known)
        # a package's __init__ is imported on the way to its modules; only real targets count
        arrows[module] = {t for t in targets
                          if not (known[t].endswith("__init__.py")
                                  and any(o.startswith(t + ".") for o in targets))}
        libraries[module] = _third_party(tree) - {os.path.basename(root)}
    return arrows, libraries


def layer(module):
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in LAYERS) else "top"


def cycles(arrows):
    """Every strongly connected component of more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in arrows.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(arrows):
        if v not in index:
            visit(v)
    return out


def violations(arrows, libraries):
    """Human-readable breaches of the layer rules (empty when the layout holds)."""
    found = []
    for module, targets in sorted(arrows.items()):
        mine = layer(module)
        for target in sorted(targets):
            theirs = layer(target)
            if theirs == "top" and target.count(".") == 0:
                continue  # the package itself (its __init__: version, code_version)
            if LAYERS[theirs] > LAYERS[mine] or (mine, theirs) in FORBIDDEN \
                    or (LAYERS[theirs] == LAYERS[mine] and theirs != mine):
                found.append(f"{module} ({mine}) imports {target} ({theirs})")
        if mine == "model":
            outside = [t for t in targets if layer(t) != "model"]
            extra = libraries[module] - KERNEL_LIBRARIES
            if outside or extra:
                found.append(f"kernel {module} imports {sorted(outside) + sorted(extra)}")
    return found


def test_every_import_goes_down_the_pipeline():
    arrows, libraries = import_graph()
    assert violations(arrows, libraries) == []


def test_there_is_no_import_cycle_lazy_imports_included():
    arrows, _ = import_graph()
    arrows = {module: {t for t in targets if (module, t) not in LAZY_EXPORTS}
              for module, targets in arrows.items()}
    assert cycles(arrows) == []


def test_the_checker_catches_a_backward_import_and_a_cycle():
    arrows = {"filsed_mpi.model.a": {"filsed_mpi.simulation.b"},
              "filsed_mpi.simulation.b": {"filsed_mpi.model.a"},
              "filsed_mpi.analysis.c": {"filsed_mpi.sweep.d"}, "filsed_mpi.sweep.d": set()}
    libraries = {name: set() for name in arrows}
    libraries["filsed_mpi.model.a"] = {"h5py"}
    found = violations(arrows, libraries)
    assert any("analysis.c (analysis) imports filsed_mpi.sweep.d" in f for f in found)
    assert any("kernel filsed_mpi.model.a" in f and "h5py" in f for f in found)
    assert cycles(arrows) == [["filsed_mpi.model.a", "filsed_mpi.simulation.b"]]


if __name__ == "__main__":
    root = sys.argv[1] if len(sys.argv) > 1 else PACKAGE
    arrows, libraries = import_graph(root)
    for module in sorted(arrows):
        print(f"{module}: {', '.join(sorted(arrows[module])) or '-'}")
    print(f"{len(arrows)} modules, {sum(map(len, arrows.values()))} arrows, "
          f"cycles: {cycles(arrows) or 'none'}")
    for line in violations(arrows, libraries):
        print("VIOLATION", line)
