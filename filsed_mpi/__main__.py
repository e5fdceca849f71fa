"""The command line, ``python -m filsed_mpi COMMAND`` (or the ``filsed`` console script).

One table of subcommands (``COMMANDS``): each entry names its option builder and its handler.
Options that several commands share (the physics of a run: scene, B, d, N, mobility, t_end)
come from one option group (``physics_options``). Every handler returns an exit status:
0 done, 2 bad input (one line naming the option and its range, before any work), 75 stopped by
a signal with every task checkpointed (resume later), 1 anything else.

Under MPI any unhandled exception on any rank becomes ``MPI_Abort`` (``abort_on_exception``, as
mpi4py's ``run`` does), so a job ends at once instead of leaving the other ranks waiting in a
collective. Both entry points, ``python -m filsed_mpi`` and ``filsed``, go through it.
"""
import os

# One BLAS thread per process: ranks share the cores, and the saddle-point solves are small
# enough that threading costs more than it gains (measured: 2 threads made a 119x119 solve 7x
# slower on this 2-core machine). Must precede the first numpy import.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import errno  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import typing  # noqa: E402

from . import __version__  # noqa: E402
from .model.mobility import MOBILITY_KINDS  # noqa: E402
from .simulation.config import ConfigError, SimulationConfig  # noqa: E402
from .simulation.fields import FIELD, SYSTEM_OPTIONS, cli_fields  # noqa: E402
from .store.atomic import OutputPathError, check_output_file, describe_os_error, \
    one_line  # noqa: E402

logger = logging.getLogger("filsed_mpi")

EXIT_USAGE = 2
#: A full disk or an I/O error: the environment, not the input, is at fault.
EXIT_ENVIRONMENT = 1
#: Exit status when stdout is a closed pipe (``status DIR | head``): 128 + SIGPIPE, as a shell
#: reports a process killed by it.
EXIT_BROKEN_PIPE = 141

#: CLI option for every config field (error messages name the option the user typed).
OPTION_OF_FIELD = {name: FIELD[name].option for name in SimulationConfig.field_names()}
#: Titles of the option groups of the config fields (``fields.Field.group``).
GROUP_TITLES = {"system": "system (docs/model.md; lengths in L, times in tau_c)",
                "numerics": "numerics (docs/numerics.md)", "output": "output"}


def _strict_number(kind):
    """``kind`` (int or float) of a command-line value written with ASCII digits only: Python
    also reads ``1_000`` and full-width or other Unicode digits (``'１'``), which a command
    line should not take silently."""
    def convert(text):
        if not text.isascii() or "_" in text or text != text.strip():
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a plain {'integer' if kind is int else 'number'} (ASCII "
                f"digits, no '_' separators or spaces)")
        return kind(text)

    convert.__name__ = kind.__name__  # argparse names the type in its "invalid ..." message
    return convert


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse that reports a bad option in one line and exits with status 2; an option
    given twice (other than the repeatable ``append`` ones) and a number with ``_`` or
    non-ASCII digits are bad options too."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {one_line(message)}\n")

    def add_argument(self, *args, **kwargs):
        if kwargs.get("type") in (int, float):
            kwargs["type"] = _strict_number(kwargs["type"])
        return super().add_argument(*args, **kwargs)

    def add_argument_group(self, *args, **kwargs):
        group = super().add_argument_group(*args, **kwargs)
        add = group.add_argument

        def strict_add(*a, **k):
            if k.get("type") in (int, float):
                k["type"] = _strict_number(k["type"])
            return add(*a, **k)

        group.add_argument = strict_add
        return group

    def parse_known_args(self, args=None, namespace=None):
        self._refuse_repeated(sys.argv[1:] if args is None else list(args))
        return super().parse_known_args(args, namespace)

    def _refuse_repeated(self, tokens):
        """``--B 1 --B 2`` kept the last value silently: refuse it, naming the option."""
        seen = {}
        for token in tokens:
            if token == "--":
                break
            if not token.startswith("-") or token in ("-", ):
                continue
            parsed = self._parse_optional(token)
            if isinstance(parsed, list):  # Python 3.12+: a list of candidates
                parsed = parsed[0] if len(parsed) == 1 else None
            if not parsed or parsed[0] is None:
                continue
            action = parsed[0]
            if isinstance(action, (argparse._AppendAction, argparse._CountAction,
                                   argparse._HelpAction, argparse._VersionAction)):
                continue
            if action in seen:
                self.error(f"{action.option_strings[-1]} given more than once (the last value "
                           f"would silently win): give it once")
            seen[action] = token


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Every option shows its default; descriptions keep their line breaks."""


def _error(command, message) -> int:
    print(f"filsed_mpi {command}: error: {one_line(message)}", file=sys.stderr)
    return EXIT_USAGE


def _config_error(command, error: ConfigError) -> int:
    option = OPTION_OF_FIELD.get(error.field, "--" + error.field.replace("_", "-"))
    return _error(command, f"{option}: {error.message}")


# ---------------------------------------------------------------------------------------------
# option groups

def _field_option(group, field, default=None, help_suffix=""):
    """The option of a config field (``fields.Field``): its type, choices, help; a flag
    (``bool``) is ``store_true``."""
    kwargs = {"help": field.help + help_suffix}
    types = set(typing.get_args(field.type)) or {field.type}
    types.discard(type(None))
    if types == {bool}:
        kwargs["action"] = "store_true"
    else:
        kwargs["default"] = default
        kind = float if field.nargs else types.pop()
        if field.nargs:
            kwargs["nargs"] = field.nargs
        if kind is not str:
            kwargs["type"] = kind
        choices = field.cli_choices or field.allowed()
        if choices is not None:
            kwargs["choices"] = choices
    if field.metavar:
        kwargs["metavar"] = field.metavar
    group.add_argument(field.option, **kwargs)


def physics_options(p, *, scene="single", B=100.0, t_end=1.0, t_end_help=""):
    """The options that say which system runs (``fields.SYSTEM_OPTIONS``): shared by
    simulate, convergence (threshold has its own, plural, ``--d``)."""
    g = p.add_argument_group(GROUP_TITLES["system"])
    defaults = {"scene": scene, "B": B, "t_end": t_end}
    for name in SYSTEM_OPTIONS:
        field = FIELD[name]
        _field_option(g, field, defaults.get(name, field.default),
                      t_end_help if name == "t_end" else "")
    return g


def _simulate_options(p):
    """Every config field that is an option (``fields.cli_fields``), in its group."""
    groups = {"system": physics_options(p)}
    for name in ("numerics", "output"):
        groups[name] = p.add_argument_group(GROUP_TITLES[name])
    fields = [field for field in cli_fields() if field.name not in SYSTEM_OPTIONS]
    for field in [field for field in fields if field.group != "output"]:
        _field_option(groups[field.group], field, field.default)
    groups["output"].add_argument("--out", default=None, help="write the run to this HDF5 file")
    for field in [field for field in fields if field.group == "output"]:
        _field_option(groups["output"], field, field.default)
    groups["output"].add_argument(
        "--json", action="store_true",
        help="print one JSON object: parameters, final observables, errors, cost, outcome")


def _convergence_options(p):
    physics_options(p, scene="III", B=1.0, t_end=5.0,
                    t_end_help=" (shortened to the last output before the reference's first "
                               "contact)")
    p.add_argument("--budget", type=float, default=30.0,
                   help="seconds a baseline run may take before its cost is extrapolated")
    p.add_argument("--out", default="convergence", help="output directory")
    p.add_argument("--solvers", nargs="+", default=["auto"], choices=FIELD["solver"].choices,
                   help="saddle-point solvers of the adaptive implicit curve, one curve each "
                        "(default: auto; e.g. auto dense-reuse)")


def _stability_options(p):
    p.add_argument("--out", default="stability/stability.csv", help="CSV table to write")


#: What ``bench --mode`` measures, and the implicit steps ``--mode krylov`` can time.
BENCH_MODES = ("all", "krylov", "products", "runner", "periodic")
KRYLOV_BENCH_SOLVERS = ("dense", "krylov", "krylov-fmm")


def _bench_options(p):
    p.add_argument("--out", default=None,
                   help="JSON file of the results (default bench/bench.json; --mode krylov "
                        "bench/krylov.json; --mode products bench/products.json; --mode "
                        "runner bench/runner.json)")
    p.add_argument("--mode", default="all", choices=BENCH_MODES,
                   help="all: the benchmarks of docs/numerics.md 'Performance'; krylov: dense "
                        "vs Krylov implicit step against the bead count (docs/numerics.md "
                        "'Many filaments: the Krylov step'); products: the mobility products, "
                        "direct and FMM, against the bead count (docs/numerics.md 'Fast mobility "
                        "products'); runner: the sweep runner's parallel efficiency and "
                        "checkpoint overhead (jobs/BENCHMARKS.md); periodic: the periodic RPY "
                        "product against free space (docs/suspensions.md)")
    p.add_argument("--products", action="store_true",
                   help="the same as --mode products")
    p.add_argument("--sizes", type=int, nargs="+", default=None, metavar="N",
                   help="bead counts: --mode krylov multiples of 30, >= 60 (default 60 ... "
                        "30000); --mode products each >= 30 (default 300 1000 3000 10000 20000 "
                        "30000)")
    p.add_argument("--rtol", type=float, default=1e-3,
                   help="step tolerance of --mode krylov (sets the GMRES tolerance, rtol/100); "
                        "default 1e-3")
    p.add_argument("--solvers", nargs="+", default=["dense", "krylov"],
                   choices=KRYLOV_BENCH_SOLVERS,
                   help="--mode krylov: the implicit steps to time (krylov-fmm: the Krylov step "
                        "on FMM products, the optional fmm3dpy)")
    p.add_argument("--sweep", default="jobs/bench.toml", metavar="FILE",
                   help="--mode runner: the sweep file it runs on 1 and 2 ranks")
    p.add_argument("--repeats", type=int, default=2,
                   help="--mode runner: interleaved repeats, best of each")


def _thermal_options(p):
    from .tools.thermal import CASES

    p.add_argument("cases", nargs="*", metavar="CASE",
                   help=f"equilibrium cases through Simulation, of {', '.join(CASES)} (default: all)")
    p.add_argument("--direct", nargs=5, default=None,
                   metavar=("N", "K", "MOBILITY", "DT_OVER_TAU_B", "STEPS"),
                   help="run the Brownian integrator alone (the tables of docs/thermal.md)")
    p.add_argument("--option", action="append", default=[], metavar="NAME=0|1",
                   help="an integrator flag of --direct (metric, hessian, drift); repeatable")
    p.add_argument("--bench", action="store_true",
                   help="time the Brownian step against the deterministic one")


def _peclet_options(p):
    _directory_option(p)


def _cloud_check_options(p):
    p.add_argument("--filaments", type=int, default=100, help="filaments M of each cloud")
    p.add_argument("--N", type=int, default=8, help="beads per filament")
    p.add_argument("--radius", type=float, default=10.0, help="cloud radius R, in L")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0 .. SEEDS-1, >= 1")
    p.add_argument("--mobility", default="oseen", choices=("oseen", "rpy"),
                   help="hydrodynamic interaction")


def _baseline_options(p):
    p.add_argument("action", choices=("save", "compare"),
                   help="save: run the baseline into DIR; compare: REF against DIR")
    p.add_argument("directories", nargs="+", metavar="DIR",
                   help="save: DIR; compare: REF DIR")


def _threads_option(p):
    p.add_argument("--threads", type=int, default=None, metavar="T",
                   help="kernel threads per rank, >= 1 (default: the rank's cores over the "
                        "ranks sharing them, docs/clusters.md)")


def _run_options(p):
    p.add_argument("sweep_file", help="TOML sweep file (docs/clusters.md)")
    p.add_argument("--out", required=True, metavar="DIR", default=argparse.SUPPRESS,
                   help="sweep directory (required)")
    _threads_option(p)


def _default_options(p):
    p.add_argument("--out", default="filsed-default", metavar="DIR", help="sweep directory")
    _threads_option(p)


def _directory_option(p):
    p.add_argument("directory", metavar="DIR", help="sweep directory")


def _resume_options(p):
    _directory_option(p)
    _threads_option(p)
    p.add_argument("--repair-manifest", action="store_true",
                   help="rebuild a damaged or missing DIR/sweep.json from DIR/sweep.toml "
                        "(finished tasks are kept; the damaged file goes to quarantine/)")


def _gather_options(p):
    _directory_option(p)
    p.add_argument("--table-only", action="store_true",
                   help="only results.csv and results.h5 (no fits, figures, report)")
    p.add_argument("--figures", default="report", choices=("report", "all"),
                   help="report: the figures the report rests on, PNG; all: also the "
                        "snapshots of every pair run and the distribution of every ensemble "
                        "observable, PNG and PDF")
    p.add_argument("--pdf", action="store_true", help="a PDF beside every PNG figure")


def _movie_options(p):
    p.add_argument("run_file", metavar="RUN.h5",
                   help="a run file (simulate --out, or a sweep's tasks/NAME.h5)")
    p.add_argument("--out", default=None,
                   help="movie file (None: RUN.mp4, or RUN.gif with --format gif)")
    p.add_argument("--format", default=None, choices=("mp4", "gif"),
                   help="mp4 (ffmpeg of the imageio-ffmpeg package) or gif (Pillow); None: "
                        "from the suffix of --out, else mp4")
    p.add_argument("--window", default="follow", choices=("follow", "fixed"),
                   help="follow: a square window that moves with the centre of mass; fixed: "
                        "one window holding every frame")
    p.add_argument("--fps", type=int, default=20,
                   help="frames per second of the movie, in [1, 120]")
    p.add_argument("--stride", type=int, default=1,
                   help="draw every STRIDE-th stored frame, >= 1")
    p.add_argument("--dpi", type=int, default=100,
                   help="pixels per inch (the frame is 4 in), in [10, 1000]")


def _threshold_options(p):
    p.add_argument("--d", type=float, nargs="+", required=True, default=argparse.SUPPRESS,
                   help="gaps d, in L (required)")
    p.add_argument("--out", required=True, metavar="DIR", default=argparse.SUPPRESS,
                   help="directory of the rounds (required)")
    p.add_argument("--B-lo", type=float, default=5.0, help="starting low guess of B*")
    p.add_argument("--B-hi", type=float, default=5000.0, help="starting high guess of B*")
    p.add_argument("--tol", type=float, default=0.1, help="stop when B_hi/B_lo <= 1 + tol")
    p.add_argument("--max-rounds", type=int, default=10, help="most rounds of sweeps")
    p.add_argument("--t-end", type=float, default=20.0, help="simulated time, tau_c")
    p.add_argument("--N", type=int, default=30, help="beads per filament")
    p.add_argument("--output-interval", type=float, default=0.05, help="tau_c")
    p.add_argument("--mobility", default="oseen", choices=tuple(MOBILITY_KINDS),
                   help="hydrodynamic interaction")
    p.add_argument("--seed", metavar="SWEEP_DIR", default=None,
                   help="reuse the free scene-III runs of this sweep directory")
    p.add_argument("--extensions", type=int, default=2,
                   help="run a round's undecided B again with 2x, 4x, ... t_end, this often")


# ---------------------------------------------------------------------------------------------
# handlers: each takes the parsed arguments and returns an exit status

def _config_from_args(args) -> SimulationConfig:
    values = {name: getattr(args, name) for name in SimulationConfig.field_names()
              if hasattr(args, name)}
    return SimulationConfig(**values)


def simulate(args) -> int:
    from .simulation.solver import Simulation
    from .store.runfile import run_file_image, run_summary

    from .store.initial import with_initial

    config = _config_from_args(args)
    try:
        config = with_initial(config).validate()
    except ConfigError as error:
        return _config_error("simulate", error)
    if args.out is not None:
        from .store.integrity import summary_path_of

        try:
            check_output_file(args.out, create_parents=False)
            check_output_file(summary_path_of(args.out), create_parents=False)
        except OutputPathError as error:
            return _error("simulate", f"--out: {error}")
    timer = None
    if not args.json:
        from .api import NOTICE_AFTER_S, compile_notice

        # the cache check is a guess from file times: say it only when the start is slow too
        notice = compile_notice(config)
        if notice:
            timer = threading.Timer(NOTICE_AFTER_S, lambda: print(
                f"{notice} (no step yet after {NOTICE_AFTER_S:g} s)", file=sys.stderr,
                flush=True))
            timer.daemon = True
            timer.start()
    start = time.perf_counter()
    try:
        simulation = Simulation(config)
    except ConfigError as error:
        if timer is not None:
            timer.cancel()
        return _config_error("simulate", error)
    if not args.json:
        from .api import ProgressLine, start_line

        print(start_line(simulation, time.perf_counter() - start), file=sys.stderr, flush=True)
        # a terminal: a line every 3 s; a log file or a batch job's output: every 30 s (and
        # always one after the first step)
        progress = ProgressLine(simulation, every=3.0 if sys.stderr.isatty() else 30.0)
        simulation.observers.append(progress)
        simulation.step_observers.append(progress.after_step)
    if timer is not None:
        simulation.step_observers.append(lambda *args: timer.cancel())
    try:
        report = simulation.run()
    finally:
        if timer is not None:
            timer.cancel()
    record = simulation.record()
    if args.out:  # the run file and its sealed summary beside it (readers check the seal)
        from .store.integrity import write_sealed_run

        write_sealed_run(args.out, run_file_image(record), run_summary(record))
    if args.json:
        print(json.dumps(run_summary(record)))
    else:
        from .store.runfile import condensed

        final, errors = condensed(record.final_observables(), record.final_errors(),
                                  record.n_fil)
        shown = ", ".join(f"{k}={_fmt(v)} +- {_fmt(errors[k + '_error'])}"
                          for k, v in final.items())
        print(f"{config.scene} B={config.B:g}: {report.outcome} at t={report.t_final:.4g} tau_c "
              f"after {report.steps} steps ({report.rejected} rejected), "
              f"{report.wall_time:.3g} s, max bond error {report.max_bond_error:.2e}, "
              f"position error {errors['position_error']:.1e} L; {shown}")
        print(f"cost: {_cost(report)}")
        thermal = record.thermal
        if config.noise_sets_the_step:
            from .simulation.config import THERMAL_ACCURACY, bond_diffusion_time
            print(f"dt = {config.time_step:.4g} tau_c, chosen by the noise: "
                  f"{config.time_step / bond_diffusion_time(config.N, config.kT):.2g} tau_b "
                  f"(tau_b = gamma0 b^2 / kT) for a {100 * THERMAL_ACCURACY:g} % weak error in "
                  f"the bond correlation (docs/thermal.md); --dt overrides")
        elif config.thermal and thermal:
            from .simulation.config import bond_diffusion_time

            ratio = config.time_step / bond_diffusion_time(config.N, config.kT)
            if ratio > 0.01:  # (issue 22, item 7: the steps split on their Brownian bridge)
                print(f"dt = {config.time_step:.4g} tau_c is {ratio:.2g} tau_b (tau_b = gamma0 "
                      f"b^2 / kT): above ~0.01 tau_b steps split on their Brownian bridge "
                      f"({thermal.get('subdivided_steps', 0)} of {report.steps} here) and the "
                      f"statistics are biased (docs/thermal.md); leave out --dt for the step "
                      f"the noise sets")
        if thermal and args.contact is None and config.contact == "repel" and config.thermal:
            print("contact: repel (the default with noise: steric repulsion between "
                  "non-neighbouring beads, so a thermal bend does not end the run; --contact "
                  "ignore for phantom chains, stop to end at the first contact)")
        if thermal:
            shown = ", ".join(
                f"{k}={_fmt(thermal[k])} +- {_fmt(thermal[k + '_error'])} "
                f"(dt bias {_fmt(thermal[k + '_bias'])})"
                for k in ("tangent_correlation", "R_ee2") if k in thermal)
            if thermal["samples"] < thermal.get("min_samples", 0):
                shown = (f"too few samples ({thermal['samples']} < {thermal['min_samples']}) "
                         f"for a time average: none reported (nan); run longer")
            print(f"time averages over t >= {thermal['t_start']:.4g} tau_c "
                  f"({thermal['samples']} samples; +- standard error, dt bias = shadow at 2 dt "
                  f"minus main): {shown}")
    return 0 if report.outcome in ("completed", "collide") else 1


def _cost(report) -> str:
    """The run's cost counters in words (``RunReport``, ``simulation.counters``)."""
    solves = max(report.solves, 1)
    if report.mobility_products == 0 and report.mobility_matrices:  # the dense path
        return (f"{report.mobility_matrices} dense mobility matrices (no products), contacts "
                f"{report.contact_seconds:.3g} s")
    return (f"{report.mobility_products} mobility products ({report.product_seconds:.3g} s, "
            f"{report.mobility_products / solves:.3g} per step solve, the samples' velocity "
            f"solves included), "
            f"{report.gmres_iterations} GMRES iterations, preconditioner "
            f"{report.preconditioner_seconds:.3g} s, contacts {report.contact_seconds:.3g} s"
            + (f", {report.mobility_matrices} dense mobility matrices"
               if report.mobility_matrices else ""))


def _fmt(value):
    """A number as ``%.5g``, a (nested) list as bracketed numbers, a dict of statistics over
    many filaments (``store.runfile.condensed``) as ``{name value, ...}``."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} {_fmt(x)}" for k, x in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in value) + "]"
    return f"{value:.5g}"


def convergence(args) -> int:
    from .tools import convergence as wp

    options = dict(scene=args.scene, B=args.B, d=args.d, N=args.N, mobility=args.mobility,
                   t_end=args.t_end)
    try:
        SimulationConfig(**options).validate()
    except ConfigError as error:
        return _config_error("convergence", error)
    rows = wp.work_precision(options, budget=args.budget, solvers=tuple(args.solvers))
    stem = os.path.join(args.out, f"work_precision_{args.scene}_B{args.B:g}"
                        + (f"_d{args.d:g}" if args.d is not None else ""))
    wp.write_table(rows, stem + ".csv")
    title = f"scene {args.scene}, B = {args.B:g}" + (f", d = {args.d:g}" if args.d else "")
    wp.work_precision_figure(rows, title, stem)
    for solver in args.solvers:
        named = "" if solver == "auto" else f" [{solver}]"
        for baseline in ("inertial", "explicit"):
            for clock in ("wall_s", "cpu_s"):
                for row in wp.speedup_at_equal_error(rows, baseline, solver, clock):
                    print(f"{baseline} dt={row['dt']:.3g}: {row['baseline_' + clock]:.4g} s"
                          f" {clock[:-2]}{' (extrapolated)' if row['extrapolated'] else ''}"
                          f" vs implicit{named} {row['implicit_' + clock]:.3g} s at position "
                          f"error {row['error_position_L']:.2e} L: ratio {row['ratio']:.3g}")
    print(f"wrote {stem}.csv, {stem}.png, {stem}.pdf")
    return 0


def stability(args) -> int:
    from .tools.stability import run_suite

    rows = run_suite(out_path=args.out)
    print(f"wrote {args.out}")
    bad = [r for r in rows if not r["finite"] or r["max_bond_error"] >= 1e-10]
    return 1 if bad else 0


def bench(args) -> int:
    from .store.atomic import write_text  # (every result file whole or not at all)

    mode = "products" if args.products else args.mode
    if mode == "products":
        from .tools.bench import run_products

        if args.sizes is not None and min(args.sizes) < 30:
            return _error("bench", f"--sizes must be >= 30 beads each, not {min(args.sizes)}")
        out = args.out or "bench/products.json"
        run_products(out_path=out, sizes=args.sizes)
        print(f"wrote {out}")
        return 0
    if mode == "periodic":
        from .model.ewald import FINUFFT_MISSING, finufft_available
        from .tools.periodic_bench import DEFAULT_SIZES, periodic_products

        if args.sizes is not None and min(args.sizes) < 16:
            return _error("bench", f"--sizes must be >= 16 beads each, not {min(args.sizes)}")
        if args.sizes is not None and len({n // 16 for n in args.sizes}) < len(args.sizes):
            return _error("bench", "--sizes: give different sizes (each is rounded down to "
                                   "whole 16-bead filaments)")
        if not finufft_available():
            return _error("bench", FINUFFT_MISSING)
        result = periodic_products(args.sizes or DEFAULT_SIZES)
        out = args.out or "bench/periodic.json"
        write_text(out, json.dumps(result, indent=1))  # (atomically)
        print(f"wrote {out}")
        return 0
    if mode == "runner":
        from .tools.runner_bench import runner_benchmark

        if args.repeats < 1:
            return _error("bench", f"--repeats: must be >= 1 (got {args.repeats})")
        if not os.path.isfile(args.sweep):
            return _error("bench", f"--sweep: {args.sweep}: no such file (the project's is "
                                   f"jobs/bench.toml in the source tree)")
        result = runner_benchmark(args.sweep, repeats=args.repeats)
        out = args.out or "bench/runner.json"
        write_text(out, json.dumps(result, indent=1))  # (atomically)
        print(json.dumps(result, indent=1))
        print(f"wrote {out}")
        return 0
    from .tools.bench import KRYLOV_SIZES, krylov_scaling, run_all

    if mode == "krylov":
        sizes = args.sizes or KRYLOV_SIZES
        if any(n < 60 or n % 30 for n in sizes):
            return _error("bench", "--sizes: bead counts must be multiples of 30, >= 60")
        if not 1e-10 <= args.rtol <= 0.1:
            return _error("bench", f"--rtol: must be in [1e-10, 0.1] (got {args.rtol:g})")
        results = krylov_scaling(sizes, rtol=args.rtol, solvers=tuple(args.solvers))
        out = args.out or "bench/krylov.json"
        write_text(out, json.dumps(results, indent=1))  # (atomically)
        print(f"wrote {out}")
        return 0
    out = args.out or "bench/bench.json"
    run_all(out_path=out)
    print(f"wrote {out}")
    return 0


#: The integrator flags ``thermal --direct --option NAME=0|1`` may switch.
THERMAL_OPTIONS = ("metric", "hessian", "drift")


def _direct_problem(direct) -> str:
    """Why ``thermal --direct N K MOBILITY DT_OVER_TAU_B STEPS`` cannot run ("" when it can)."""
    N, K, mobility, fraction, steps = direct
    try:
        N, K, fraction, steps = int(N), float(K), float(fraction), int(steps)
    except ValueError:
        return "N and STEPS must be integers, K and DT_OVER_TAU_B numbers"
    if not 3 <= N <= 1000:
        return f"N must be in [3, 1000] (got {N})"
    if not (K > 0 and math.isfinite(K)):
        return f"K must be a finite number > 0 (got {K:g})"
    if mobility not in ("rpy", "none"):
        return f"MOBILITY must be rpy or none (got {mobility!r})"
    if not (0 < fraction <= 10 and math.isfinite(fraction)):
        return f"DT_OVER_TAU_B must be in (0, 10] (got {fraction:g})"
    if not 10 <= steps <= 10**8:
        return f"STEPS must be in [10, 1e8] (got {steps})"
    return ""


def thermal(args) -> int:
    from .tools.thermal import CASES, run_checks

    unknown = [name for name in args.cases if name not in CASES]
    if unknown:
        return _error("thermal", f"unknown case(s) {', '.join(unknown)}; known: "
                                 f"{', '.join(CASES)}")
    pairs = [f.split("=", 1) for f in args.option]
    if any(len(p) != 2 or p[0] not in THERMAL_OPTIONS or p[1] not in ("0", "1") for p in pairs):
        return _error("thermal", f"--option takes NAME=0 or NAME=1, NAME one of "
                                 f"{', '.join(THERMAL_OPTIONS)}")
    options = {key: value == "1" for key, value in pairs}
    if args.direct is not None:
        problem = _direct_problem(args.direct)
        if problem:
            return _error("thermal", f"--direct: {problem}")
    return run_checks(args.cases, direct=args.direct, options=options, bench=args.bench)


def peclet(args) -> int:
    from .store.sweepdir import SweepDirectory
    from .tools.peclet import summarise

    folder = SweepDirectory(args.directory)
    if not folder.is_sweep() or not os.path.isdir(folder.file("tasks")):
        return _error("peclet", f"{args.directory}: not a sweep directory (no "
                                f"{SweepDirectory.MANIFEST} and tasks/)")
    names = folder.summary_names()
    finished = [name for name in names if folder.is_finished(name)]
    if len(finished) < len(names):
        print(f"filsed_mpi peclet: {len(names) - len(finished)} task summaries do not verify "
              f"(see status) and are left out", file=sys.stderr)
    print(summarise([folder.read_summary(name) for name in finished]))
    return 0


def cloud_check(args) -> int:
    from .tools.cloud_check import check

    if args.seeds < 1:
        return _error("cloud-check", f"--seeds: must be >= 1 (got {args.seeds})")
    try:
        SimulationConfig(scene="cloud", filaments=args.filaments, radius=args.radius, N=args.N,
                         mobility=args.mobility).validate()
    except ConfigError as error:
        return _config_error("cloud-check", error)
    check(args.filaments, args.N, args.radius, range(args.seeds), args.mobility)
    return 0


def baseline(args) -> int:
    from .tools.baseline import compare, save

    wanted = 1 if args.action == "save" else 2
    if len(args.directories) != wanted:
        return _error("baseline", f"{args.action} takes {wanted} director"
                                  f"{'y' if wanted == 1 else 'ies'} (got "
                                  f"{len(args.directories)})")
    if args.action == "save":
        save(args.directories[0])
        return 0
    return compare(*args.directories)


def _refuse_on_rank0(comm, command, message) -> int:
    """Every rank ends with the usage status; rank 0 alone says why."""
    if comm.Get_rank() == 0:
        _error(command, message)
    return EXIT_USAGE


def run(args) -> int:
    from .sweep.campaign import run_sweep, world
    from .sweep.spec import SweepError, load_sweep

    comm = world()
    try:
        sweep = load_sweep(args.sweep_file)
    except SweepError as error:
        return _refuse_on_rank0(comm, "run", error)
    if args.threads is not None and args.threads < 1:
        return _refuse_on_rank0(comm, "run", f"--threads must be >= 1, not {args.threads}")
    return run_sweep(sweep, args.out, comm=comm, verbose=args.verbose, threads=args.threads)


def default(args) -> int:
    from .sweep.campaign import run_sweep, world
    from .sweep.spec import default_sweep

    comm = world()
    if args.threads is not None and args.threads < 1:
        return _refuse_on_rank0(comm, "default", f"--threads must be >= 1, not {args.threads}")
    return run_sweep(default_sweep(), args.out, comm=comm, verbose=args.verbose,
                     command="default", threads=args.threads)


def resume(args) -> int:
    from .sweep.campaign import CampaignError, run_sweep, stored_sweep, world

    comm = world()
    try:
        sweep = stored_sweep(args.directory)
    except CampaignError as error:
        return _refuse_on_rank0(comm, "resume", error)
    if args.threads is not None and args.threads < 1:
        return _refuse_on_rank0(comm, "resume", f"--threads must be >= 1, not {args.threads}")
    return run_sweep(sweep, args.directory, comm=comm, verbose=args.verbose, command="resume",
                     threads=args.threads, repair_manifest=args.repair_manifest)


def status(args) -> int:
    from .sweep.campaign import CampaignError, sweep_status
    from .sweep.runner import EXIT_INTERRUPTED

    try:
        line, table, finished = sweep_status(args.directory)
    except CampaignError as error:
        return _error("status", error)
    print(line)
    print(table)
    # Scripts decide on a requeue from this status: 0 every task finished, 75 work remains.
    return 0 if finished else EXIT_INTERRUPTED


def gather(args) -> int:
    from .analysis.table import gather as gather_table
    from .store.sweepdir import SweepDirectory, SweepDirectoryError

    folder = SweepDirectory(args.directory)
    try:
        table = gather_table(args.directory)
    except SweepDirectoryError as error:
        return _error("gather", error)
    for row in table.rows:
        if row.get("outcome") == "damaged":
            print(f"damaged: {folder.result_path(row['name'])}: {row['reason']} (not in the "
                  f"table's values; 'resume {args.directory}' recomputes it)", file=sys.stderr)
    print(f"{len(table)} tasks -> {folder.table_csv}, {folder.table_h5}")
    if not args.table_only:
        from .analysis.report import print_summary, write_report

        print_summary(write_report(args.directory, figures=args.figures,
                                   pdf=args.pdf or args.figures == "all"), args.directory)
    return 0


#: The movie's integer options: frames per second; every STRIDE-th stored frame (a stride
#: beyond the run's frames draws its first one alone); pixels per inch of a 4-inch frame.
MOVIE_FPS, MOVIE_STRIDE, MOVIE_DPI = (1, 120), (1, None), (10, 1000)


def movie(args) -> int:
    import io

    from .analysis.frames import load_trajectory
    from .analysis.movie import MissingPackage, check_output, default_output, make_movie, \
        mp4_or_gif
    from .store.integrity import RunFileError, read_sealed

    fmt = args.format or ("gif" if (args.out or "").lower().endswith(".gif") else "mp4")
    out = args.out or default_output(args.run_file, fmt)
    for option, value, (low, high) in (("--fps", args.fps, MOVIE_FPS),
                                       ("--stride", args.stride, MOVIE_STRIDE),
                                       ("--dpi", args.dpi, MOVIE_DPI)):
        if value < low or (high is not None and value > high):  # one line, exit 2
            allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
            return _error("movie", f"{option}: must be an integer {allowed} (got {value})")
    try:
        data, sealed = read_sealed(args.run_file)  # its seal before a byte is drawn
    except RunFileError as error:
        return _error("movie", error)
    fmt, out, notice = mp4_or_gif(fmt, out)
    try:
        check_output(out)  # (inside a sweep directory: never through a link)
    except OutputPathError as error:
        return _error("movie", f"--out: {error}" if args.out else error)
    try:
        trajectory = load_trajectory(io.BytesIO(data))
    except Exception as error:  # noqa: BLE001 (any unreadable content of the user's file)
        reason = f"{type(error).__name__}: {error}".splitlines()[0]
        return _error("movie", f"{args.run_file}: not a readable run file ({reason})")
    if not sealed:
        print(f"filsed_mpi movie: note: {args.run_file} was written before run files were "
              f"sealed: its content is not checked", file=sys.stderr)
    if notice:
        print(f"filsed_mpi movie: note: {notice}", file=sys.stderr)
    try:
        frames, trajectory = make_movie(args.run_file, out, trajectory=trajectory, fmt=fmt,
                                        window=args.window, fps=args.fps, stride=args.stride,
                                        dpi=args.dpi)
    except (MissingPackage, OutputPathError) as error:
        return _error("movie", error)
    except OSError as error:
        return _error("movie", describe_os_error(error))
    except (KeyError, IndexError, TypeError, ValueError) as error:  # content the drawing refuses
        return _error("movie", f"{args.run_file}: not a readable run file "
                               f"({type(error).__name__}: {error})".splitlines()[0])
    note = (" (this run file holds the final positions only: one frame)"
            if trajectory.get("final_only") else "")
    print(f"wrote {out}: {frames} frame(s){note}")
    return 0


def threshold(args) -> int:
    from .sweep.campaign import world
    from .sweep.threshold import RoundSettings, threshold_search

    settings = RoundSettings(t_end=args.t_end, N=args.N, output_interval=args.output_interval,
                             mobility=args.mobility)
    return threshold_search(world(), args.out, args.d, settings, B_lo=args.B_lo,
                            B_hi=args.B_hi, tol=args.tol, max_rounds=args.max_rounds,
                            seed=args.seed, extensions=args.extensions)


#: name -> (options, handler, one-line help, description)
COMMANDS = {
    "simulate": (_simulate_options, simulate, "run one simulation",
                 "Run one simulation of a scene (docs/model.md §5). Lengths in L, times in "
                 "tau_c, velocities in L/tau_c."),
    "run": (_run_options, run, "run a sweep file on every MPI rank (resumes an existing DIR)",
            "Run every task of a sweep file (docs/clusters.md) on all MPI ranks into DIR, then "
            "gather results.csv and results.h5. On an existing DIR holding the same sweep it "
            "resumes. Exit status 0 done, 2 bad input, 75 stopped by a signal (resume later)."),
    "default": (_default_options, default, "run the default sweep (39 tasks; what make run does)",
                "The default sweep: every scene at B = 10, 100, 1000 and four distances, "
                "2-4 minutes on 2 cores (mpirun -n 2 python -m filsed_mpi default)."),
    "resume": (_resume_options, resume, "continue the sweep in DIR",
               "Continue the sweep stored in DIR (its sweep.toml): finished tasks are skipped, "
               "unfinished ones continue from their newest valid checkpoint."),
    "status": (_directory_option, status, "tasks done, unfinished, pending in DIR",
               "List the tasks of DIR and their outcomes. Exit status 0 when every task has "
               "finished, 75 when work remains (for requeue decisions in scripts)."),
    "gather": (_gather_options, gather,
               "write DIR/results.csv, results.h5 and the paper's report",
               "Gather the finished tasks of DIR into results.csv and results.h5, then the "
               "paper's report (report.md, exponents.csv, phase_diagram.csv, figures/)."),
    "movie": (_movie_options, movie, "render a run file's filaments as an mp4 or gif movie",
              "Draw the filaments of one run file frame by frame in the plane of motion (x-z, "
              "the field along -z; scene I's y offset projected away, filaments in two "
              "colours), equal axes, the time in tau_c, a window following the centre of mass "
              "(or --window fixed). MP4 needs imageio-ffmpeg (pip install "
              "'filsed_mpi[view]'); --format gif needs nothing more."),
    "threshold": (_threshold_options, threshold,
                  "bisect the scene-III threshold B*(d) in rounds of sweeps",
                  "Locate B*(d) (docs/model.md §7) by bisection in log B, each round an "
                  "ordinary sweep run on all MPI ranks into DIR/d<d>/round<k>/. Run again to "
                  "continue an interrupted search."),
    "convergence": (_convergence_options, convergence,
                    "work-precision report: error against wall time per integrator",
                    "Run each integrator over a ladder of steps (and rtol) for one scene, "
                    "measure the errors of A, v and the positions against a tight reference, "
                    "write a CSV table and a log-log PNG/PDF (docs/numerics.md)."),
    "stability": (_stability_options, stability, "the stiff and extreme cases (make stability)",
                  "Run the stability suite (filsed_mpi/tools/stability.py) into a CSV table."),
    "bench": (_bench_options, bench, "performance benchmarks (make bench)",
              "Time steps, mobility products and whole runs (filsed_mpi/tools/bench.py)."),
    "thermal": (_thermal_options, thermal, "equilibrium checks of the Brownian dynamics",
                "Free chains without field against the exact worm-like chain (docs/thermal.md; "
                "filsed_mpi/tools/thermal.py): cases through Simulation, --direct the "
                "integrator alone, --bench the step cost."),
    "peclet": (_peclet_options, peclet, "cost and time-step bias per (Pe, B) of a noisy sweep",
               "Per (Pe, B) of the sweep in DIR: members, failures, wall time per task, split "
               "fraction, shadow biases (docs/ensembles.md, 'The Peclet sweep'; "
               "filsed_mpi/tools/peclet.py)."),
    "cloud-check": (_cloud_check_options, cloud_check,
                    "a cloud's settling speed against the drop theory, over seeds",
                    "Exact instantaneous velocities of cloud starts, the excess over an "
                    "isolated filament against 0.8 (M-1) L/(R ln(L/b)) (docs/clouds.md; "
                    "filsed_mpi/tools/cloud_check.py)."),
    "baseline": (_baseline_options, baseline,
                 "save or compare the behaviour baseline of a refactor",
                 "save DIR: run a fixed set of simulations and a seeded sweep and store every "
                 "number they produce; compare REF DIR: list the differences, exit 1 if any "
                 "(filsed_mpi/tools/baseline.py; about 5 minutes on 2 cores)."),
}


def build_parser():
    parser = OneLineErrorParser(
        prog="filsed_mpi", formatter_class=HelpFormatter,
        description="Sedimentation of hydrodynamically interacting semiflexible filaments, "
                    "and MPI parameter sweeps of it. Documentation: docs/ in the source "
                    "tree (docs/README.md is its index).")
    parser.add_argument("--version", action="version", version=f"filsed_mpi {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND",
                                       parser_class=OneLineErrorParser)
    for name, (options, handler, summary, description) in COMMANDS.items():
        p = subparsers.add_parser(name, help=summary, description=description,
                                  formatter_class=HelpFormatter)
        options(p)
        p.set_defaults(handler=handler)
    return parser


def main(argv=None) -> int:
    try:
        return _dispatch(argv)
    except BrokenPipeError:
        # the reader of stdout went away (``status DIR | head``): no traceback, and no second
        # error when Python flushes stdout at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


def _dispatch(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # bad option (2, message printed), --help or --version (0)
        return stop.code
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return args.handler(args)
    except OSError as error:
        if isinstance(error, BrokenPipeError) or _ranks() > 1 or args.verbose:
            raise  # several ranks: abort_on_exception ends the job; -v: the whole traceback
        print(f"filsed_mpi {args.command}: error: {one_line(describe_os_error(error))}",
              file=sys.stderr)
        return EXIT_ENVIRONMENT if _environmental(error) else EXIT_USAGE


def _ranks() -> int:
    mpi = sys.modules.get("mpi4py.MPI")
    return mpi.COMM_WORLD.Get_size() if mpi is not None and mpi.Is_initialized() else 1


def _environmental(error: OSError) -> bool:
    """A full disk or an I/O error: not the user's mistake (exit 1, not 2)."""
    return "no space left" in describe_os_error(error) or error.errno == errno.EIO


def abort_on_exception(run):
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
            error = sys.exc_info()[1]
            verbose = "-v" in sys.argv or "--verbose" in sys.argv
            if isinstance(error, OSError) and not verbose:  # one line; -v for the traceback
                sys.stderr.write(f"filsed_mpi: rank {rank}{where}: {describe_os_error(error)}; "
                                 f"aborting job (the last checkpoints stand: resume later)\n")
            else:
                sys.stderr.write(f"filsed_mpi: unhandled exception on rank {rank}{where}, "
                                 f"aborting job\n")
                traceback.print_exc()
            sys.stderr.flush()
            mpi.COMM_WORLD.Abort(1)
        raise




def console_main() -> int:
    """The ``filsed`` console script: the same as ``python -m filsed_mpi``."""
    return abort_on_exception(main)


if __name__ == "__main__":
    sys.exit(console_main())
