"""The ti-tendon command line.

  ti-tendon solve MODEL [--json OUT.json] [--rerun OUT.rrd] [--tol] [--max-iter]
                  [--arch] [--precision] [--method]
  ti-tendon study sensitivity [--out DIR] [--postures ...] [--no-rerun]
  ti-tendon study robustness [--samples N] [--seed S] [--chunk C] [--workers W] [--out DIR] [--resume]
                             [--no-rerun]
  ti-tendon infer TARGET --tests systematic|random --n-tests N [--seed S] [--out DIR] [--resume]
                  [--force] [--refine K] [--seeds S ... [--workers N | --scheduler HOST:PORT]]
  ti-tendon explore TARGET [--runs 10] [--tests 20] [--seed S] [--workers N] [--out DIR] [--resume]
                  [--scheduler HOST:PORT] [--test-space declared|vertical]
                  [--disagreement scaled|relative] [--force] [--refine K]
  ti-tendon bench [--quick] [--arch] [--json OUT.json]
  ti-tendon canonical MODEL --target TARGET --out CANON.toml [--json] [--fig]  (or --group FILES...)
  ti-tendon --version;  --verbose (anywhere) shows Taichi's start-up messages

Exit status: 0 success (converged); 2 invalid input (one line on stderr, no
traceback, nothing written, checked before any work); 3 not converged
(results still written); 130 interrupted.

A study writing an ``--out`` folder (study sensitivity/robustness, infer,
explore, canonical --group) holds ``OUT/.ti-tendon.lock`` while it runs
(`ti_tendon.artifacts.lock_output_dir`): a second run into that folder exits 2
naming the running one's pid; a stale lock (its process gone) is taken over,
said in one line.

Every user mistake is an `ti_tendon.errors.InputError` (bad model or target
file, unavailable backend, unusable output path, a study that cannot run on
its input); `main` catches it once and prints it as one line.  Output paths
are checked up front (`ti_tendon.artifacts.check_output_file` /
`check_output_dir`), and a non-CPU ``--arch`` is probed in a child process
before any work (`ti_tendon.runtime.probe`).
"""
from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

from .errors import InputError, UsageError  # noqa: E402,F401  (UsageError re-exported)

EXIT_OK, EXIT_INVALID, EXIT_NOT_CONVERGED, EXIT_INTERRUPTED = 0, 2, 3, 130
ARCH_CHOICES = ["cpu", "cuda", "vulkan", "metal", "gpu"]

DESCRIPTION = ("Quasi-static tendon networks on Taichi kernels (units: mm, N, MPa): "
               "relax a model file, run the paper's studies, infer a hidden network's "
               "topology, measure the solver's speed.")
EPILOG = ("exit status: 0 success; 2 invalid input (one line on stderr, nothing written); "
          "3 not converged (results still written); 130 interrupted.  "
          "'ti-tendon COMMAND --help' shows each command's options and defaults.")


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line on stderr and exit 2
    (argparse's own print the usage block first).  Sub-command parsers are made
    with the parent's class, so every parser in the tree behaves so; arguments
    left over after a sub-command name that sub-command
    (``ti-tendon study sensitivity: error: unrecognized arguments: --samples 5``)."""

    def error(self, message):
        message = " ".join(str(message).split())
        sys.stderr.write(f"{self.prog}: error: {message} (see --help)\n")
        sys.exit(EXIT_INVALID)

    def parse_args(self, args=None, namespace=None):
        args, extras = self.parse_known_args(args, namespace)
        if extras:
            prog = getattr(args, "_prog", None) or self.prog
            sys.stderr.write(f"{prog}: error: unrecognized arguments: {' '.join(extras)} "
                             "(see --help)\n")
            sys.exit(EXIT_INVALID)
        if hasattr(args, "_prog"):
            del args._prog
        return args


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows '(default: …)' for every option that has one; options whose
    default is decided later (None) or a flag (False) say so in their help."""

    def _get_help_string(self, action):
        if (action.default is None or action.default is False or action.default is True
                or "default" in (action.help or "")):      # already said in words
            return action.help
        return super()._get_help_string(action)


def _positive_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number: {text!r}")
    return v


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1: {text!r}")
    return v


def _verbose_option(p, top: bool = False):
    # SUPPRESS in the sub-commands, so their absence does not overwrite the top-level flag
    p.add_argument("--verbose", action="store_true",
                   default=False if top else argparse.SUPPRESS,
                   help="show Taichi's start-up messages (quiet by default)")


def _solver_options(p):
    p.add_argument("--tol", type=_positive_float, default=None,
                   help="convergence tolerance, relative to the largest load "
                        "(default 1e-6 in f64, 1e-3 in f32)")
    p.add_argument("--max-iter", type=_positive_int, default=200_000,
                   help="most relaxation sweeps")
    p.add_argument("--arch", default="cpu", choices=ARCH_CHOICES,
                   help="Taichi backend; a GPU arch this machine lacks is refused (exit 2)")
    p.add_argument("--precision", default="f64", choices=["f64", "f32"],
                   help="floating-point precision of the solve")
    p.add_argument("--method", default="auto",
                   choices=["auto", "relax", "newton", "jacobi", "accelerated"],
                   help="solver: auto (Newton for strings and rods without bones, planes "
                        "or particles, else relax), relax (Nesterov-accelerated relaxation; "
                        "'accelerated' is its old name), newton, jacobi (plain relaxation)")


# --- solve ---------------------------------------------------------------------------
def _summary_table(data: dict) -> str:
    """The result as plain text: element tensions, then support reactions."""
    rows = [("element", "kind", "tension (N)", "length (mm)", "strain")]
    for group, kind in (("strings", "string"), ("rods", "rod")):
        for name, e in data[group].items():
            slack = " (slack)" if e.get("slack") else ""
            rows.append((name, kind, f"{e['tension']:.6g}{slack}", f"{e['length']:.6g}",
                         f"{e['strain']:.4g}"))
    for name, e in data["bones"].items():
        f = e["contact_force"]
        rows.append((name, "bone", f"{e['tension']:.6g}",
                     "", "contact " + ", ".join(f"{c:.4g}" for c in f) + " N"))
    lines = _columns(rows)
    react = [("node", "reaction x (N)", "y (N)", "z (N)")]
    for name, n in data["nodes"].items():
        if "reaction" in n:
            react.append((name, *(f"{c + 0.0:.6g}" for c in n["reaction"])))
    if len(react) > 1:
        lines += [""] + _columns(react)
    return "\n".join(lines)


def _columns(rows) -> list[str]:
    widths = [max(len(str(r[c])) for r in rows) for c in range(len(rows[0]))]
    return ["  ".join(str(v).ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows]


STILL_FALLING = 0.9     # the unbalanced force fell below this share over the last half


def _why_not_converged(data: dict, model, kw: dict) -> None:
    """A mechanism diagnosed after a run stopped by ``--max-iter``: the strings
    may be slack only because the run was cut short (``--max-iter 5``).  If the
    unbalanced force was still falling — after all the sweeps below
    `STILL_FALLING` × what it was after half of them — say so ("not converged in
    N sweeps") instead of "mechanism".  The half-length run is made only for
    runs of at most `RECHECK_MAX` sweeps (it costs half the run again)."""
    diag = data.get("diagnostics", {})
    n = int(data.get("iterations", 0))
    if "mechanism" not in diag or kw.get("max_iter") is None or n < kw["max_iter"]:
        return
    if n > RECHECK_MAX:
        return
    from .solver import solve

    half = solve(model, **dict(kw, max_iter=n // 2))
    before, after = float(half.residual[0]), float(data["residual"])
    if after < STILL_FALLING * before:
        unit = "Newton iterations" if data.get("method") == "newton" else "sweeps"
        diag.pop("mechanism")
        diag["why"] = (f"not converged in {n} {unit}: the unbalanced force was still falling "
                       f"({before:.3g} N after {n // 2}, {after:.3g} N after {n}); "
                       "raise --max-iter")


RECHECK_MAX = 20_000   # sweeps: longer runs keep the solver's own diagnosis


def _cmd_solve(args) -> int:
    from .artifacts import (JSON_SIGNIFICANT_F32, JSON_SIGNIFICANT_F64, check_output_file,
                            largest_magnitude, write_json, zero_negligible)
    from .model_file import load_model
    from .runtime import ensure

    if args.json is not None:
        check_output_file(args.json, "JSON result")
    if args.rerun is not None:
        check_output_file(args.rerun, "Rerun recording")
    model = load_model(args.model)
    ensure(args.arch, args.precision)          # an unavailable backend: exit 2, nothing run
    kw = dict(tol=args.tol, max_iter=args.max_iter, arch=args.arch, precision=args.precision,
              method=args.method)
    if args.rerun:
        from .recording import record_solve
        result = record_solve(args.rerun, model, **kw)
    else:
        from .solver import solve
        result = solve(model, **kw)
    data = result.to_dict(0)
    if not data["converged"]:
        _why_not_converged(data, model, kw)
    # forces below 1e-12 of the case's largest (loads included) are round-off: written 0
    import numpy as np
    loads = np.abs(np.asarray(getattr(model, "loads", 0.0), float))
    data = zero_negligible(data, max(largest_magnitude(data),
                                     float(loads.max()) if loads.size else 0.0))
    if args.json:
        write_json(args.json, data, significant=JSON_SIGNIFICANT_F64 if args.precision == "f64"
                   else JSON_SIGNIFICANT_F32)
    else:
        print(_summary_table(data))
    status = "converged" if data["converged"] else "NOT converged"
    unit = "Newton iterations" if data["method"] == "newton" else "sweeps"
    print(f"{model.name}: {status} in {data['iterations']} {unit}, residual "
          f"{data['residual']:.3g} N (tolerance {data['tolerance']:.3g} N)", file=sys.stderr)
    if not data["converged"]:
        why = data.get("diagnostics", {}).get("why", "")
        if why:
            print(f"  {why}", file=sys.stderr)
        for w in data.get("diagnostics", {}).get("worst_nodes", [])[:5]:
            print(f"  node {w['node']}: unbalanced {w['residual']:.3g} N", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    return EXIT_OK


# --- the studies (their modules never import this one) -------------------------------
def _check_out_dir(args) -> None:
    if getattr(args, "out", None) is not None:
        from .artifacts import check_output_dir
        check_output_dir(args.out)


def _study_out(args) -> None:
    if args.out is None:
        args.out = f"results/{args.name}"
    _check_out_dir(args)
    from .artifacts import lock_output_dir
    lock_output_dir(args.out)          # a second run into it: exit 2 (released by main)


def _cmd_sensitivity(args) -> int:
    _study_out(args)
    from .studies import sensitivity
    return sensitivity.main(args)


def _cmd_robustness(args) -> int:
    _study_out(args)
    from .studies import robustness
    return robustness.main(args)


def _cmd_infer(args) -> int:
    _check_out_dir(args)
    from .studies import planar_ga
    return planar_ga.main(args)


def _cmd_explore(args) -> int:
    _check_out_dir(args)
    from .studies import eea
    return eea.main(args)


def _cmd_bench(args) -> int:
    if args.json is not None:
        from .artifacts import check_output_file
        check_output_file(args.json, "benchmark JSON")
    from .runtime import ensure
    ensure(args.arch, "f64")
    from .studies import bench
    return bench.main(args)


# --- canonical forms (issue 13; the study is ti_tendon.studies.canonical) -------------
def _cmd_canonical(args) -> int:
    from .artifacts import check_output_dir, check_output_file

    for path, what in ((args.json, "reduction report"), (args.fig, "figure")):
        if path is not None:
            check_output_file(path, what)
    if args.out is not None:
        (check_output_dir if args.group else check_output_file)(args.out)
    from .studies import canonical
    return canonical.main(args)


def _add_canonical(command) -> None:
    c = command("canonical", "canonical form of an inferred model; equivalence classes")
    c.add_argument("model", nargs="?", default=None,
                   help="model file with a [lattice] section (e.g. infer's best_after_test_KK.toml)")
    c.add_argument("--group", nargs="+", metavar="FILE", default=None,
                   help="instead of MODEL: group these models into network and function classes")
    c.add_argument("--target", required=True,
                   help="bundled target name (a, winslow) or a target file: supplies the tests")
    c.add_argument("--tests", choices=["systematic", "random"], default=None,
                   help="tests the canonical form is built on (default: the target's own kind)")
    c.add_argument("--n-tests", type=_positive_int, default=None,
                   help="number of tests (default: every systematic test, or 30 random ones)")
    c.add_argument("--seed", type=int, default=0, help="seed of the random and held-out tests")
    c.add_argument("--out", default=None,
                   help="CANON.toml to write; with --group a folder "
                        "(default results/equivalent-TARGET)")
    c.add_argument("--json", default=None, help="write the reduction report here (MODEL mode)")
    c.add_argument("--fig", default=None,
                   help="MODEL mode: draw the model, its canonical form and the target's (PNG)")
    c.add_argument("--held-out", type=_positive_int, default=100,
                   help="--group: held-out random tests for the function classes")
    c.add_argument("--agree", type=_positive_float, default=0.05,
                   help="--group: models agree when max held-out |dR|/|R_target| is at most this")
    c.set_defaults(func=_cmd_canonical)


def _inference_options(p):
    """Options shared by ``infer`` and ``explore`` (ti_tendon.inference, issue 12)."""
    p.add_argument("--force", action="store_true",
                   help="run even if the data cannot identify the network (one grounded "
                        "node, reactions fixed by statics; see docs/inference.md)")
    p.add_argument("--refine", type=_positive_int, default=None, metavar="K",
                   help="after each test's evolution, K Levenberg–Marquardt iterations on "
                        "the best model's rest lengths (default off)")


def _add_solve(command) -> None:
    """``ti-tendon solve``."""
    s = command("solve", "relax one model file to equilibrium")
    s.add_argument("model", help="model file (TOML, see the README)")
    s.add_argument("--json", help="write the result here (default: print a summary table)")
    s.add_argument("--rerun", help="write a Rerun recording (.rrd) of the relaxation here")
    _solver_options(s)
    s.set_defaults(func=_cmd_solve)


def _add_studies(command) -> None:
    """``ti-tendon study STUDY``: one parser per study, each with its own options."""
    studies = command("study", "run a study of the paper").add_subparsers(
        dest="name", required=True, metavar="STUDY")

    def study(name, help_text, func):          # one parser, its own options, per study
        c = studies.add_parser(name, help=help_text, description=help_text,
                               formatter_class=_Formatter)
        c.set_defaults(_prog=c.prog)       # names the study in a usage error
        _verbose_option(c)
        c.add_argument("--out", default=None, help=f"output folder (default results/{name})")
        c.add_argument("--no-rerun", action="store_true", help="skip the Rerun recording")
        c.set_defaults(func=func)
        return c

    sens = study("sensitivity", "the finger's sensitivity to topology, insertion and "
                 "posture (paper §II-C, Figs. 6 and 7)", _cmd_sensitivity)
    sens.add_argument("--postures", nargs="+", default=["extended", "flexed"],
                      choices=["extended", "flexed"], help="finger postures to solve")
    rob = study("robustness", "the sensitivity study's conclusions over sampled fingers",
                _cmd_robustness)
    rob.add_argument("--samples", type=_positive_int, default=10,
                     help="sampled fingers (default 10)")
    rob.add_argument("--seed", type=int, default=0,
                     help="seed; sample i is drawn from (seed, i) (default 0)")
    rob.add_argument("--chunk", type=_positive_int, default=None,
                     help="samples solved together in one batch (default 25)")
    rob.add_argument("--resume", action="store_true",
                     help="continue from the checkpoint in --out")
    rob.add_argument("--workers", type=_positive_int, default=None,
                     help="chunks solved side by side in worker processes (default: one "
                          "per CPU, at most one per chunk; 1: in this process)")


def _add_infer(command) -> None:
    """``ti-tendon infer``."""
    inf = command("infer", "infer a hidden planar network with the GA")
    inf.add_argument("target", help="bundled target name (a, winslow) or a target model file")
    inf.add_argument("--tests", choices=["systematic", "random"], default=None,
                     help="kind of force tests (default: the target's own)")
    inf.add_argument("--n-tests", type=_positive_int, default=None,
                     help="number of tests (default: every systematic test, or the "
                          "study's default number of random tests)")
    inf.add_argument("--seed", type=int, default=0, help="random seed (runs are reproducible)")
    inf.add_argument("--out", default=None, help="output folder (default results/infer-TARGET)")
    inf.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    _inference_options(inf)                    # --force, --refine (issue 12)
    inf.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                     help="run these seeds side by side into OUT/seed_S (instead of --seed)")
    inf.add_argument("--workers", type=_positive_int, default=None,
                     help="with --seeds: worker processes (default: one per CPU)")
    inf.add_argument("--scheduler", default=None, metavar="HOST:PORT",
                     help="with --seeds: run on this Dask scheduler (see docs/eea.md)")
    inf.set_defaults(func=_cmd_infer)


def _add_bench(command) -> None:
    """``ti-tendon bench``."""
    b = command("bench", "measure solver speed on this machine")
    b.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    b.add_argument("--arch", default="cpu", choices=ARCH_CHOICES, help="Taichi backend")
    b.add_argument("--json", help="also write the measurements here")
    b.set_defaults(func=_cmd_bench)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(prog="ti-tendon", description=DESCRIPTION, epilog=EPILOG,
                formatter_class=_Formatter)
    p.add_argument("--version", action="version", version=f"ti-tendon {__version__}")
    _verbose_option(p, top=True)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name, help_text):
        c = sub.add_parser(name, help=help_text, description=help_text, formatter_class=_Formatter)
        c.set_defaults(_prog=c.prog)       # names the command in a usage error
        _verbose_option(c)
        return c

    _add_solve(command)
    _add_studies(command)
    _add_infer(command)

    ex = command("explore", "estimation–exploration: intelligent vs random tests")
    ex.add_argument("target", nargs="?", default=None,
                    help="bundled target name or a target model file (or --targets N)")
    ex.add_argument("--runs", type=_positive_int, default=10, help="runs per arm")
    ex.add_argument("--tests", type=_positive_int, default=20, help="tests per run")
    ex.add_argument("--seed", type=int, default=0, help="random seed of the study")
    ex.add_argument("--workers", type=_positive_int, default=None,
                    help="worker processes (default: one per CPU, at most one per run)")
    ex.add_argument("--out", default=None, help="output folder (default results/explore-TARGET)")
    ex.add_argument("--resume", action="store_true", help="continue from the checkpoints in --out")
    _inference_options(ex)                     # --force, --refine (issue 12)
    ex.add_argument("--scheduler", default=None, metavar="HOST:PORT",
                    help="run the cycles on this Dask scheduler instead of local workers "
                         "(Dask, installed with ti-tendon; see docs/eea.md)")
    ex.add_argument("--test-space", choices=["declared", "vertical"], default=None,
                    help="candidate, random and held-out tests: the target's declared random "
                         "ranges, or the paper's vertical tension at the input nodes "
                         "(default declared)")
    ex.add_argument("--disagreement", choices=["scaled", "relative"], default=None,
                    help="test-choice measure: |d_A - d_B| in units of the target's typical "
                         "response, or v1's relative form (default scaled; docs/eea.md)")
    ex.add_argument("--preset", choices=["ours", "paper"], default=None,
                    help="settings: ours (default) or the paper's §II-E (docs/eea.md)")
    ex.add_argument("--chooser", nargs="+", default=None,
                    choices=["disagreement", "committee", "coverage", "random"],
                    help="test choosers, one arm each beside random (default disagreement)")
    ex.add_argument("--targets", type=_positive_int, default=None, metavar="N",
                    help="instead of TARGET: N generated planar targets (seeded by --seed)")
    ex.add_argument("--population", type=_positive_int, default=None,
                    help="models per population (reduced runs; default the preset's)")
    ex.add_argument("--stagnation", type=_positive_int, default=None,
                    help="generations without improvement before the next test (reduced "
                         "runs; default the preset's)")
    ex.set_defaults(func=_cmd_explore)

    _add_bench(command)
    _add_canonical(command)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "verbose", False):
        from .runtime import set_verbose
        set_verbose(True)
    from .artifacts import release_output_locks
    try:
        return args.func(args)
    except InputError as exc:
        print("ti-tendon: " + " ".join(str(exc).split()), file=sys.stderr)   # one line
        return EXIT_INVALID
    except KeyboardInterrupt:
        print("ti-tendon: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        release_output_locks()         # the --out folder's lock (artifacts.lock_output_dir)


if __name__ == "__main__":
    sys.exit(main())
