"""Command line: ``python -m filsed_mpi [simulate | run | resume | status | gather ...]``.

- ``simulate``: one run, options for every parameter (``--help`` lists them with units).
- ``convergence``: work-precision table and figure for one scene (``convergence.py``).
- ``stability``: the stiff and extreme cases (``stability.py``, ``make stability``).
- ``bench``: performance benchmarks (``bench.py``, ``make bench``).
- ``run SWEEP.toml --out DIR``, ``resume DIR``, ``status DIR``, ``gather DIR``: parameter
  sweeps on all MPI ranks (``runner_cli.py``).
- no arguments (what ``mpirun -n 2 python -m filsed_mpi`` and ``make run`` start): the default
  sweep (``sweep.DEFAULT_SWEEP_TOML``) into ``./filsed-default/``.

Under MPI any unhandled exception on any rank becomes ``MPI_Abort`` so the job ends at once
instead of leaving the other ranks waiting in a collective.
"""
import os

# One BLAS thread per process: ranks share the cores, and the saddle-point solves are small
# enough that threading costs more than it gains (measured: 2 threads made a 119x119 solve 7x
# slower on this 2-core machine). Must precede the first numpy import.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402

from .simulation.config import DEFAULT_DT, DEFAULT_RTOL, ConfigError, SimulationConfig  # noqa: E402

logger = logging.getLogger("filsed_mpi")

#: CLI option for every config field (error messages name the option the user typed).
OPTION_OF_FIELD = {name: "--" + name.replace("_", "-") for name in SimulationConfig.field_names()}


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse that reports a bad option in one line and exits with status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _simulate_parser(subparsers):
    p = subparsers.add_parser(
        "simulate", help="run one simulation",
        description="Run one simulation of a MODEL.md scene. Lengths in L, times in tau_c, "
                    "velocities in L/tau_c.")
    p.add_argument("--scene", default="single", help="single, I, II or III (MODEL.md 5)")
    p.add_argument("--B", type=float, default=100.0,
                   help="flexibility F_e L^2/kappa, > 0 (default 100)")
    p.add_argument("--d", type=float, default=None,
                   help="distance of the closest beads of the two filaments at t=0, in L; "
                        "> 2a = L/(N-1); two-filament scenes only")
    p.add_argument("--N", type=int, default=30, help="beads per filament, 3..1000 (default 30)")
    p.add_argument("--L", type=float, default=1.0, help="contour length, > 0 (default 1)")
    p.add_argument("--gamma0", type=float, default=5.0,
                   help="bead friction 6 pi eta a, > 0 (default 5)")
    p.add_argument("--force", type=float, default=None,
                   help="total force F_e on one filament, > 0; only sets the clock "
                        "(default: the F_e that makes tau_c one time unit)")
    p.add_argument("--mobility", default="oseen", help="oseen (default), rpy or none")
    p.add_argument("--tilt", type=float, default=0.0,
                   help="initial angle of a single filament in the x-z plane, rad, in "
                        "[-1.5, 1.5] (default 0: perpendicular to the field)")
    p.add_argument("--pin-separation", action="store_true",
                   help="hold the centres of mass at their initial separation")
    p.add_argument("--integrator", default="implicit",
                   help="implicit (default, overdamped) or inertial (the paper's MD scheme)")
    p.add_argument("--order", type=int, default=2, choices=(1, 2),
                   help="order of the implicit scheme: 1 backward Euler, 2 BDF2 (default)")
    p.add_argument("--dt", type=float, default=None,
                   help=f"fixed time step in tau_c, > 0 (default: adaptive for implicit, "
                        f"{DEFAULT_DT['inertial']} for inertial)")
    p.add_argument("--rtol", type=float, default=None,
                   help=f"local error tolerance of the adaptive implicit scheme, in "
                        f"[1e-10, 0.1] (default {DEFAULT_RTOL:g}); not with --dt")
    p.add_argument("--t-end", type=float, default=1.0, help="simulated time in tau_c, > 0")
    p.add_argument("--output-interval", type=float, default=None,
                   help="sampling interval in tau_c, in [dt, t_end] (default t_end/100)")
    p.add_argument("--bead-mass", type=float, default=None,
                   help="bead mass of the inertial scheme, > 0 (default pi/(2 N^3))")
    p.add_argument("--contact", default="stop",
                   help="stop (default: first contact of beads ends the run as collide) or "
                        "repel (steric repulsion between non-bonded beads, the run goes on)")
    p.add_argument("--steric-strength", type=float, default=100.0,
                   help="stiffness of the repulsion in units of (F_e/N)/a, > 0 (default 100: "
                        "one bead's weight overlaps two beads by 1%% of a radius)")
    p.add_argument("--out", default=None, help="write the run to this HDF5 file")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object: parameters, final observables, cost, outcome")
    return p


def _convergence_parser(subparsers):
    p = subparsers.add_parser(
        "convergence", help="work-precision report: error against wall time per integrator",
        description="Run each integrator over a ladder of steps (and rtol) for one scene, "
                    "measure the errors of A, v and the positions against a tight reference, "
                    "write a CSV table and a log-log PNG/PDF (filsed_mpi/convergence.py).")
    p.add_argument("--scene", default="III", help="single, I, II or III (default III)")
    p.add_argument("--B", type=float, default=1.0, help="flexibility F_e L^2/kappa, > 0")
    p.add_argument("--d", type=float, default=None,
                   help="starting distance of the closest beads, in L (two-filament scenes)")
    p.add_argument("--N", type=int, default=30, help="beads per filament, 3..1000")
    p.add_argument("--mobility", default="oseen", help="oseen (default), rpy or none")
    p.add_argument("--t-end", type=float, default=5.0,
                   help="simulated time in tau_c, > 0 (default 5; shortened to the last output "
                        "before the reference's first contact)")
    p.add_argument("--budget", type=float, default=30.0,
                   help="seconds a baseline run may take before its cost is extrapolated")
    p.add_argument("--out", default="convergence", help="output directory")


def convergence(args) -> int:
    from .tools import convergence as wp

    options = dict(scene=args.scene, B=args.B, d=args.d, N=args.N, mobility=args.mobility,
                   t_end=args.t_end)
    try:
        SimulationConfig(**options).validate()
    except ConfigError as error:
        return _config_error("convergence", error)
    rows = wp.work_precision(options, budget=args.budget)
    stem = os.path.join(args.out, f"work_precision_{args.scene}_B{args.B:g}"
                        + (f"_d{args.d:g}" if args.d is not None else ""))
    wp.write_table(rows, stem + ".csv")
    title = f"scene {args.scene}, B = {args.B:g}" + (f", d = {args.d:g}" if args.d else "")
    wp.work_precision_figure(rows, title, stem)
    for baseline in ("inertial", "explicit"):
        for row in wp.speedup_at_equal_error(rows, baseline):
            print(f"{baseline} dt={row['dt']:.3g}: {row['baseline_wall_s']:.4g} s"
                  f"{' (extrapolated)' if row['extrapolated'] else ''} vs implicit "
                  f"{row['implicit_wall_s']:.3g} s at position error "
                  f"{row['error_position_L']:.2e} L: ratio {row['ratio']:.3g}")
    print(f"wrote {stem}.csv, {stem}.png, {stem}.pdf")
    return 0


def _stability_parser(subparsers):
    p = subparsers.add_parser(
        "stability", help="run the stiff/extreme stability suite (filsed_mpi/stability.py)")
    p.add_argument("--out", default="stability/stability.csv", help="CSV table to write")


def stability(args) -> int:
    from .tools.stability import run_suite

    rows = run_suite(out_path=args.out)
    print(f"wrote {args.out}")
    bad = [r for r in rows if not r["finite"] or r["max_bond_error"] >= 1e-10]
    return 1 if bad else 0


def _bench_parser(subparsers):
    p = subparsers.add_parser("bench", help="performance benchmarks (filsed_mpi/bench.py)")
    p.add_argument("--out", default="bench/bench.json", help="JSON file of the results")


def bench(args) -> int:
    from .tools.bench import run_all

    run_all(out_path=args.out)
    print(f"wrote {args.out}")
    return 0


def _config_error(command, error) -> int:
    option = OPTION_OF_FIELD.get(error.field, "--" + error.field.replace("_", "-"))
    message = str(error).split(": ", 1)[1]
    print(f"filsed_mpi {command}: error: {option}: {message}", file=sys.stderr)
    return 2


def _config_from_args(args) -> SimulationConfig:
    values = {name: getattr(args, name) for name in SimulationConfig.field_names()
              if hasattr(args, name)}
    return SimulationConfig(**values)


def simulate(args) -> int:
    from .store.runfile import run_summary, write_run
    from .simulation.solver import Simulation

    config = _config_from_args(args)
    try:
        simulation = Simulation(config)
    except ConfigError as error:
        return _config_error("simulate", error)
    report = simulation.run()
    if args.out:
        write_run(args.out, simulation)
    if args.json:
        print(json.dumps(run_summary(simulation)))
    else:
        final, errors = simulation.final_observables(), simulation.final_errors()
        shown = ", ".join(f"{k}={_fmt(v)} +- {_fmt(errors[k + '_error'])}"
                          for k, v in final.items())
        print(f"{config.scene} B={config.B:g}: {report.outcome} at t={report.t_final:.4g} tau_c "
              f"after {report.steps} steps ({report.rejected} rejected), "
              f"{report.wall_time:.3g} s, max bond error {report.max_bond_error:.2e}, "
              f"position error {errors['position_error']:.1e} L; {shown}")
    return 0 if report.outcome in ("completed", "collide") else 1


def _fmt(value):
    if isinstance(value, list):
        return "[" + ", ".join(f"{x:.5g}" for x in value) + "]"
    return f"{value:.5g}"


def build_parser():
    parser = OneLineErrorParser(prog="filsed_mpi", description=__doc__.split("\n")[0])
    parser.add_argument("--out-dir", default="filsed-default",
                        help="directory of the default sweep (no subcommand)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress")
    subparsers = parser.add_subparsers(dest="command", parser_class=OneLineErrorParser)
    _simulate_parser(subparsers)
    _convergence_parser(subparsers)
    _stability_parser(subparsers)
    _bench_parser(subparsers)
    from .sweep.campaign import add_subcommands  # sweeps: run, resume, status, gather

    add_subcommands(subparsers)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if args.command == "simulate":
        return simulate(args)
    if args.command == "convergence":
        return convergence(args)
    if args.command == "stability":
        return stability(args)
    if args.command == "bench":
        return bench(args)
    from .sweep.campaign import default_sweep_job, dispatch

    if args.command is not None:
        return dispatch(args)
    return default_sweep_job(args)


def _abort_on_exception(run):
    """Run ``run()``; under MPI with more than one rank, turn an exception into MPI_Abort."""
    try:
        return run()
    except SystemExit:
        raise
    except BaseException:
        mpi = sys.modules.get("mpi4py.MPI")
        if mpi is not None and mpi.COMM_WORLD.Get_size() > 1:
            import traceback

            rank = mpi.COMM_WORLD.Get_rank()
            runner = sys.modules.get("filsed_mpi.sweep.runner")
            task = runner.current_task_label() if runner is not None else None
            where = f" in task {task}" if task else ""
            sys.stderr.write(f"filsed_mpi: unhandled exception on rank {rank}{where}, "
                             f"aborting job\n")
            traceback.print_exc()
            sys.stderr.flush()
            mpi.COMM_WORLD.Abort(1)
        raise


if __name__ == "__main__":
    sys.exit(_abort_on_exception(main))
