"""Issue 18, item 1 (HYDRO): one hydrodynamics object, two saddle-point strategies, small
kernel signatures, one RPY pair formula. The rules as assertions, with the counts printed
(``python tests/test_house_hydro.py`` prints them all)."""
import ast
import inspect
import pathlib
import re

import numpy as np
import pytest

import filsed_mpi
from filsed_mpi.model.hydrodynamics import FreeSpace
from filsed_mpi.model.mobility import FREE_DRAINING, OSEEN, RPY, mobility_matrix_reference

PACKAGE = pathlib.Path(filsed_mpi.__file__).parent
MAX_SIGNATURE = 10
MAX_MOBILITY_KIND_FILES = 3


def _sources(folder=""):
    return sorted((PACKAGE / folder).rglob("*.py"))


def _text(path):
    return path.read_text(encoding="utf-8")


def krylov_branches():
    """``solver == "krylov"`` (either quote, either side) under simulation/integrators/."""
    pattern = re.compile(r"""solver\s*[!=]=\s*["']krylov["']|["']krylov["']\s*[!=]=\s*\S*solver""")
    return [(p.name, len(pattern.findall(_text(p))))
            for p in _sources("simulation/integrators") if pattern.search(_text(p))]


def mobility_kind_files():
    return [str(p.relative_to(PACKAGE)) for p in _sources() if "mobility_kind" in _text(p)]


def signatures(folder="model"):
    """``(parameter count, file, function)`` of every function under ``folder``; ``*args``
    and ``**kwargs`` count one each."""
    rows = []
    for path in _sources(folder):
        for node in ast.walk(ast.parse(_text(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = node.args
                count = (len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
                         + (a.vararg is not None) + (a.kwarg is not None))
                if a.args and a.args[0].arg in ("self", "cls"):
                    count -= 1
                rows.append((count, path.name, node.name))
    return sorted(rows, reverse=True)


#: The RPY coefficient expressions (Rotne-Prager / Beenakker): the far form's identity and
#: dyad factors and the overlap form's identity, as the kernels write them.
RPY_EXPRESSIONS = (r"1\.0 \+ 2\.0 \* a2r2 / 3\.0", r"1\.0 - 2\.0 \* a2r2",
                   r"1\.0 - 9\.0 \* r / \(32\.0 \* a\)")


def rpy_formula_copies():
    counts = {}
    for expression in RPY_EXPRESSIONS:
        counts[expression] = sum(len(re.findall(expression, _text(p)))
                                 for p in _sources("model"))
    return counts


def test_no_krylov_branches_in_the_integrators():
    found = krylov_branches()
    print(f"solver == 'krylov' branches in simulation/integrators/: {sum(n for _, n in found)}"
          f" {found}")
    assert not found


def test_few_files_name_the_mobility_kind():
    files = mobility_kind_files()
    print(f"files naming mobility_kind: {len(files)} {files}")
    assert len(files) <= MAX_MOBILITY_KIND_FILES


def test_model_signatures_are_small():
    rows = signatures("model")
    print(f"widest function signature in model/: {rows[0]}")
    assert rows[0][0] <= MAX_SIGNATURE, rows[:5]


def test_the_inertial_kernel_takes_a_record():
    rows = [r for r in signatures("simulation/integrators") if r[2] == "inertial_step"]
    print(f"inertial_step parameters: {rows[0][0]}")
    assert rows[0][0] <= MAX_SIGNATURE


def test_one_rpy_pair_formula():
    counts = rpy_formula_copies()
    print(f"copies of the RPY pair formula in model/: {max(counts.values())} {counts}")
    assert all(n == 1 for n in counts.values()), counts


def test_integrator_defaults_for_the_loop():
    from filsed_mpi.simulation.integrators import BrownianIntegrator, ImplicitIntegrator, Integrator
    assert np.isnan(Integrator.local_error)
    assert Integrator.solver_error == 0.0 and Integrator.subdivided_steps == 0
    assert "diagnose" in vars(Integrator)
    # the Brownian integrator composes; it inherits none of the implicit machinery
    assert not issubclass(BrownianIntegrator, ImplicitIntegrator)
    solver = _text(PACKAGE / "simulation" / "solver.py")
    stepping = _text(PACKAGE / "simulation" / "stepping.py")
    for name in ("local_error", "solver_error", "subdivided_steps"):
        assert f'getattr(main, "{name}"' not in solver + stepping
        assert f"getattr(self.integrator, \"{name}\"" not in solver
    assert 'hasattr(main, "diagnose")' not in solver


def test_saddle_points_share_one_interface():
    from filsed_mpi.simulation.integrators.saddle import SADDLE_POINTS
    verbs = ("solve", "velocities", "step_error", "diagnose", "state", "load_state")
    for name, strategy in SADDLE_POINTS.items():
        assert strategy.name == name
        for verb in verbs:
            assert callable(getattr(strategy, verb)), (name, verb)
        assert list(inspect.signature(strategy.solve).parameters) == \
            ["self", "r_star", "psi", "h", "time", "external", "contacts"]


def _beads(kind, overlapping):
    rng = np.random.default_rng(11 + kind)
    n, a = 40, 0.05
    spread = 0.08 if overlapping else 1.0  # 0.08: many pairs closer than 2a
    positions = rng.uniform(-spread, spread, (n, 3))
    forces = rng.standard_normal((n, 3))
    return FreeSpace(kind, 5.0, a), positions, forces


CASES = [(FREE_DRAINING, False), (OSEEN, False), (RPY, False), (RPY, True)]


@pytest.mark.parametrize("kind,overlapping", CASES)
def test_hydrodynamics_product_matrix_and_self_blocks_agree(kind, overlapping):
    hydrodynamics, positions, forces = _beads(kind, overlapping)
    if overlapping:
        distances = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
        assert (distances[np.triu_indices(len(positions), 1)] < 2 * hydrodynamics.a).sum() > 10
    M = hydrodynamics.matrix(positions)
    np.testing.assert_array_equal(M, M.T)
    np.testing.assert_allclose(M, mobility_matrix_reference(positions, 5.0, hydrodynamics.a,
                                                            kind), rtol=1e-13, atol=0)
    product = hydrodynamics.product(positions, forces)
    scale = np.abs(M @ forces.ravel()).max()
    assert np.abs(product.ravel() - M @ forces.ravel()).max() <= 1e-12 * scale
    np.testing.assert_array_equal(hydrodynamics.apply(positions)(forces), product)
    n_fil, N = 4, 10
    blocks = hydrodynamics.self_blocks(positions, n_fil, N)
    for f in range(n_fil):
        rows = slice(3 * N * f, 3 * N * (f + 1))
        np.testing.assert_array_equal(blocks[f], M[rows, rows])
    if kind != OSEEN:  # Oseen is not positive definite; free draining and RPY are
        L = hydrodynamics.cholesky(positions)
        np.testing.assert_allclose(L @ L.T, M, atol=1e-13 * np.abs(M).max())
    np.testing.assert_array_equal(hydrodynamics.displacement(positions[0], positions[1]),
                                  positions[0] - positions[1])


def test_the_system_builds_one_hydrodynamics():
    from filsed_mpi.simulation.system import FilamentSystem
    system = FilamentSystem(n_fil=2, N=5, B=10.0, mobility="rpy")
    assert system.hydrodynamics is system.hydrodynamics
    assert system.hydrodynamics.record == (system.gamma0, system.a, RPY)
    summed = system.hydrodynamics.summed("auto", 1e-5)
    assert (summed.summation, summed.eps, summed.kind) == ("auto", 1e-5, RPY)
    with pytest.raises(Exception):
        system.hydrodynamics.kind = OSEEN  # frozen


if __name__ == "__main__":
    print("solver == 'krylov' branches:", krylov_branches())
    print("files naming mobility_kind:", mobility_kind_files())
    print("widest signatures in model/:", signatures("model")[:5])
    print("RPY formula copies:", rpy_formula_copies())
