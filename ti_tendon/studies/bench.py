"""``ti-tendon bench``: measure the solver on this machine, side by side in one run.

What it measures (SPEC.md, Performance):
* 5×5 GA lattices (the ``a`` target's lattice, random rest lengths drawn as the
  GA draws its first population, random tests), side by side on the same
  networks at tol 1e-3 (what the GA uses) and 1e-6: the general relaxation
  kernel (the engine before this work: its algorithm and layout), the
  specialised planar relaxation kernel, Newton and ``auto``, each from a cold
  start and warm-started (a child one link away from its converged parent),
  with ratios to the general kernel; plain damped block Jacobi and the
  per-network SciPy reference (`ti_tendon.reference`); f64 and f32;
* sweeps to tolerance on a 20-segment hanging chain, both methods;
* the 24-case finger sensitivity study: wall time cold (a fresh process with an
  empty Taichi kernel cache: JIT included) and warm (a second run in one process);
* GA and estimation–exploration throughput: a fixed short run of each, with the
  relaxation alone (``TI_TENDON_METHOD=relax``) and with ``auto``, same seed.
Numbers are what this machine did in this run; ratios within the run are the
meaningful comparison on a shared machine.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def _lattice_problem(n: int, seed: int = 0):
    from ..inference.ga import GAConfig
    from ..inference.lattice import build_lattice
    from ..inference.targets import load_target

    target = load_target("a")
    lattice = build_lattice(target)
    rng = np.random.default_rng(seed)
    lo, hi = GAConfig().init_range
    rest = lattice.span[None] * rng.uniform(lo, hi, (n, lattice.n_links))
    loads = lattice.loads(target.random_tests(rng, n))
    # a child: one link of each parent mutated as the GA does (N(0, 0.01 span))
    child = rest.copy()
    link = rng.integers(0, lattice.n_links, n)
    child[np.arange(n), link] += rng.normal(0.0, 0.01, n) * lattice.span[link]
    return lattice, rest, child, loads


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _stats(r):
    it = r.iterations
    return {"converged": float(r.converged.mean()), "sweeps_mean": float(it.mean()),
            "sweeps_median": float(np.median(it)), "sweeps_max": int(it.max())}


ENGINES = (  # (key, label, what it runs)
    ("general", "general relaxation kernel (3-D, run-time topology)"),
    ("planar", "specialised relaxation (2-D, topology compiled in)"),
    ("newton", "Newton (banded Cholesky, energy line search)"),
    ("auto", "auto (ti_tendon.solve default)"),
)


def _engine(key: str, tol: float):
    from ..solvers import Newton, Relaxation, SolverOptions
    opts = SolverOptions(tol=tol)
    if key == "general":
        return Relaxation(opts, kernel="general")
    if key == "planar":
        return Relaxation(opts, kernel="planar")
    if key == "newton":
        return Newton(opts)
    return None   # auto: ti_tendon.solve


def bench_lattices(n: int, n_jacobi: int, n_reference: int, arch: str = "cpu",
                   precision: str = "f64", engines=("general", "planar", "newton", "auto"),
                   tols=(1e-3, 1e-6)) -> dict:
    """Every engine on the same ``n`` GA lattices, cold and warm (a child one link
    away from its converged parent), at each tolerance; ratios to the general kernel."""
    from ..solver import make_params, make_state, solve

    lattice, rest, child, loads = _lattice_problem(n)
    m = lattice.model
    kw = dict(arch=arch, precision=precision)
    _, jit = _timed(lambda: solve(m, rest_length=rest[:2], loads=loads[:2], max_iter=5, **kw))
    p_cold, start = make_params(m, rest_length=rest, loads=loads)
    s_cold = make_state(m, p_cold, start)
    p_child, _ = make_params(m, rest_length=child, loads=loads)
    out = {"precision": precision, "arch": arch, "networks": n, "jit_s": jit, "tols": {}}
    for tol in tols:
        rows = {}
        for key in engines:
            eng = _engine(key, tol)

            def run(params, state):
                if eng is None:
                    return solve(m, rest_length=params.rest_length, loads=params.loads,
                                 state=state, tol=tol, **kw)
                return eng.solve(m, params, state)
            _, compile_s = _timed(lambda: run(p_cold.take(slice(0, 2)),
                                              s_cold.take(slice(0, 2))))
            cold, t_cold = _timed(lambda: run(p_cold, s_cold))
            warm_start = make_state(m, p_child, None, cold.state)
            warm, t_warm = _timed(lambda: run(p_child, warm_start))
            rows[key] = {"first_call_s": compile_s, "method": cold.method,
                         "cold": {"eq_per_s": n / t_cold, "seconds": t_cold, **_stats(cold)},
                         "warm": {"eq_per_s": n / t_warm, "seconds": t_warm, **_stats(warm),
                                  "already_in_equilibrium": float(np.mean(warm.iterations
                                                                          == 0))}}
            if cold.fallback is not None:
                rows[key]["fallback"] = float(cold.fallback.mean())
        base = rows.get("general")
        if base:
            for key, r in rows.items():
                for phase in ("cold", "warm"):
                    r[phase]["speedup_over_general"] = (r[phase]["eq_per_s"]
                                                        / base[phase]["eq_per_s"])
        out["tols"][f"{tol:g}"] = rows
    ref_tol = f"{tols[-1]:g}"
    if n_jacobi:
        from ..solvers import Relaxation, SolverOptions
        jac_eng = Relaxation(SolverOptions(tol=tols[-1]), momentum=False)
        idx = slice(0, n_jacobi)
        jac, t_jac = _timed(lambda: jac_eng.solve(m, p_cold.take(idx), s_cold.take(idx)))
        out["jacobi_cold"] = {"eq_per_s": n_jacobi / t_jac, "seconds": t_jac, "tol": tols[-1],
                              "networks": n_jacobi, **_stats(jac)}
        acc = _engine("general", tols[-1]).solve(m, p_cold.take(idx), s_cold.take(idx))
        both = jac.converged & acc.converged
        if both.any():
            out["sweep_ratio_jacobi_over_accelerated"] = float(
                jac.iterations[both].mean() / acc.iterations[both].mean())
    if n_reference:
        from ..reference import solve_reference

        def ref():
            ok = 0
            for b in range(n_reference):
                _, conv, _ = solve_reference(m, rest[b], loads[b], tol=tols[-1])
                ok += conv
            return ok
        ok, t_ref = _timed(ref)
        out["scipy_reference"] = {"eq_per_s": n_reference / t_ref, "networks": n_reference,
                                  "converged": ok / n_reference, "tol": tols[-1]}
        for key, r in out["tols"][ref_tol].items():
            r["cold"]["speedup_over_reference"] = r["cold"]["eq_per_s"] / (n_reference / t_ref)
    return out


def chain_model(segments: int = 20):
    """A hanging chain: ``segments`` strings in series between two anchors 200 mm
    apart, 1 N on every joint (E = 1000 MPa, r = 0.5 mm)."""
    from ..builder import ModelBuilder

    b = ModelBuilder(f"{segments}-segment chain")
    span = 200.0
    for i in range(segments + 1):
        b.add_node(f"p{i}", [span * i / segments, 0.0], fixed=i in (0, segments))
    for i in range(segments):
        b.add_string(f"s{i}", f"p{i}", f"p{i + 1}", modulus=1000.0, radius=0.5,
                     rest_length=1.02 * span / segments)
    for i in range(1, segments):
        b.add_load(f"p{i}", [0.0, -1.0])
    return b.finalize()


def bench_chain(arch: str = "cpu") -> dict:
    from ..solver import solve

    m = chain_model(20)
    out = {}
    for method in ("relax", "jacobi"):
        r, t = _timed(lambda: solve(m, method=method, max_iter=2_000_000, arch=arch))
        out[method] = {"sweeps": int(r.iterations[0]), "converged": bool(r.converged[0]),
                       "seconds": t}
    out["sweep_ratio"] = out["jacobi"]["sweeps"] / max(out["relax"]["sweeps"], 1)
    return out


def bench_finger_study() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=os.path.join(tmp, "cache"),
                   TI_SKIP_VERSION_CHECK="ON")
        code = ("import time,sys;t=time.perf_counter();"
                "from ti_tendon.studies import sensitivity as s;"
                f"s.run({os.path.join(tmp, 'cold')!r}, rerun=False, progress=False);"
                "print('COLD', time.perf_counter()-t);"
                "t=time.perf_counter();"
                f"s.run({os.path.join(tmp, 'warm')!r}, rerun=False, progress=False);"
                "print('WARM', time.perf_counter()-t)")
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True)
        total = time.perf_counter() - t0
        if proc.returncode not in (0, 3):
            return {"error": proc.stderr.strip().splitlines()[-1:]}
        vals = dict(line.split() for line in proc.stdout.splitlines()
                    if line.startswith(("COLD", "WARM")))
        return {"cold_s_incl_python_start": total - float(vals["WARM"]),
                "cold_s": float(vals["COLD"]), "warm_s": float(vals["WARM"])}


def bench_test_choice(n_candidates: int = 2000, n_tests: int = 10) -> dict:
    """The estimation–exploration test choice on ``winslow`` (CPU, as the study
    runs): two models (random genomes, as after a restart) in equilibrium under
    ``n_tests`` tests, the most disagreeing of ``n_candidates`` random candidate
    tests, chosen by the default linear screening and by solving every
    candidate on both models."""
    from ..inference.eea import EEAConfig, choose_test, observe, solve_pairs
    from ..inference.ga import init_population
    from ..inference.lattice import build_lattice
    from ..inference.targets import load_target

    target = load_target("winslow")
    lattice = build_lattice(target)
    cfg = EEAConfig()
    rng = np.random.default_rng(0)
    models = init_population(rng, lattice, 2, cfg.init_range)
    tests = target.random_tests(rng, n_tests)
    anchors = []
    for m in models:
        pr = solve_pairs(lattice, np.repeat(m[None], n_tests, axis=0), tests, max_iter=20000,
                         tol=1e-6)
        anchors.append((tests, pr.positions, pr.reaction))
    scales = observe(target, tests).scales()
    cand = target.random_tests(rng, n_candidates)
    kw = dict(anchors=anchors, warm=cfg.candidate_warm, max_iter=cfg.candidate_max_iter,
              tol=cfg.candidate_tol)
    choose_test(lattice, models, cand[:4], scales, mode="exact", **kw)   # compile first
    lin = choose_test(lattice, models, cand, scales, mode="linear",
                      verify=cfg.candidate_verify, **kw)
    ex = choose_test(lattice, models, cand, scales, mode="exact", **kw)
    return {"candidates": n_candidates, "tests_so_far": n_tests,
            "linear": {"seconds": lin.seconds, "sweeps": lin.sweeps,
                       "solved": int(min(cfg.candidate_verify, n_candidates))},
            "exact": {"seconds": ex.seconds, "sweeps": ex.sweeps,
                      "converged": float(ex.converged.mean())},
            "linear_pick_rank_in_exact": ex.rank_of(lin.index),
            "linear_pick_disagreement_over_best": float(ex.disagreement[lin.index]
                                                        / ex.disagreement[ex.index])}


def _fmt_lattice(r: dict) -> list[str]:
    lines = [f"  GA lattices ({r['precision']}, {r['arch']}): {r['networks']} networks, "
             f"JIT of the first solve {r['jit_s']:.1f} s"]
    for tol, rows in r["tols"].items():
        lines.append(f"    tol {tol}:")
        for key, label in ENGINES:
            if key not in rows:
                continue
            row = rows[key]
            for phase in ("cold", "warm"):
                s = row[phase]
                ratio = s.get("speedup_over_general")
                lines.append(f"      {label if phase == 'cold' else '':52s} {phase:4s} "
                             f"{s['eq_per_s']:9.0f} eq/s"
                             + (f" {ratio:5.1f}×" if ratio is not None else "")
                             + f"  iterations mean {s['sweeps_mean']:6.1f} max "
                               f"{s['sweeps_max']:6d}  converged {s['converged']:.1%}")
            if row["first_call_s"] > 1.0:
                lines.append(f"      {'':52s} (first call {row['first_call_s']:.1f} s: "
                             "tracing/compiling)")
    if "scipy_reference" in r:
        s = r["scipy_reference"]
        lines.append(f"    SciPy trust-exact, per network (tol {s['tol']:g}): "
                     f"{s['eq_per_s']:.1f} eq/s ({s['networks']} networks, converged "
                     f"{s['converged']:.0%}); cold speed-up over it: " + ", ".join(
                         f"{k} {v['cold']['speedup_over_reference']:.0f}×"
                         for k, v in r["tols"][f"{s['tol']:g}"].items()))
    if "sweep_ratio_jacobi_over_accelerated" in r:
        lines.append(f"    plain Jacobi needs {r['sweep_ratio_jacobi_over_accelerated']:.1f}× "
                     "the sweeps of the accelerated relaxation (same networks)")
    return lines


def bench_study_throughput(kind: str) -> dict:
    """A fixed short GA (``infer a``, 2 systematic tests) or estimation–exploration
    run (``explore winslow``, 1 + 1 runs × 2 tests, 1 worker) with the relaxation
    alone (``TI_TENDON_METHOD=relax``, the engine before Newton) and with 'auto',
    same seed, in fresh processes: wall time and evaluations per second."""
    out = {}
    for method in ("relax", "auto"):
        with tempfile.TemporaryDirectory() as tmp:
            folder = os.path.join(tmp, "run")
            if kind == "ga":
                cmd = ["infer", "a", "--tests", "systematic", "--n-tests", "2", "--out", folder]
            else:
                cmd = ["explore", "winslow", "--runs", "1", "--tests", "2", "--workers", "1",
                       "--out", folder]
            env = dict(os.environ, TI_TENDON_METHOD=method, TI_SKIP_VERSION_CHECK="ON")
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "ti_tendon.cli", *cmd], env=env,
                                  capture_output=True, text=True)
            wall = time.perf_counter() - t0
            row = {"wall_s": wall, "exit": proc.returncode}
            summary = os.path.join(folder, "summary.json")
            if os.path.exists(summary):
                import json
                with open(summary) as fh:
                    data = json.load(fh)
                evals = data.get("evaluations")
                if isinstance(evals, list):      # per test, cumulative
                    evals = evals[-1] if evals else None
                if isinstance(evals, dict):
                    evals = None
                if evals:
                    row["evaluations"] = evals
                    row["evaluations_per_s"] = evals / wall
                for key in ("best_fitness", "heldout_error", "fitness"):
                    if key in data:
                        row[key] = data[key]
            elif proc.returncode != 0:
                row["error"] = proc.stderr.strip().splitlines()[-1:] if proc.stderr else []
            out[method] = row
    if out["relax"].get("wall_s") and out["auto"].get("wall_s"):
        out["speedup"] = out["relax"]["wall_s"] / out["auto"]["wall_s"]
    return out


def main(args) -> int:
    from ..runtime import BackendError, ensure

    quick = bool(getattr(args, "quick", False))
    arch = getattr(args, "arch", "cpu")
    try:
        ensure(arch, "f64")
    except BackendError as exc:
        print(f"ti-tendon: {exc}", file=sys.stderr)
        return 2
    n = 200 if quick else 2000
    report = {"machine": {"cpus": os.cpu_count(), "arch": arch}}
    print(f"ti-tendon bench on {os.cpu_count()} CPU(s), arch {arch}"
          f"{' (quick)' if quick else ''}", flush=True)
    # the planar kernel's first compile takes ~30 s: not in a smoke run
    engines = ("general", "newton", "auto") if quick else ("general", "planar", "newton", "auto")
    report["lattice_f64"] = bench_lattices(n, n_jacobi=20 if quick else 100,
                                           n_reference=5 if quick else 20, arch=arch,
                                           engines=engines)
    print("\n".join(_fmt_lattice(report["lattice_f64"])), flush=True)
    report["chain"] = bench_chain(arch)
    c = report["chain"]
    print(f"  20-segment hanging chain: accelerated {c['relax']['sweeps']} sweeps, "
          f"Jacobi {c['jacobi']['sweeps']} sweeps ({c['sweep_ratio']:.0f}× fewer)", flush=True)
    if arch == "cpu":  # the study's solves run on the CPU
        report["test_choice"] = t = bench_test_choice()
        print(f"  EEA test choice (winslow, {t['candidates']} candidates x 2 models, "
              f"{t['tests_so_far']} tests so far): linear screening {t['linear']['seconds']:.2f} s "
              f"({t['linear']['solved']} solved), every candidate solved "
              f"{t['exact']['seconds']:.2f} s; the screened pick ranks "
              f"#{t['linear_pick_rank_in_exact'] + 1} exactly "
              f"({t['linear_pick_disagreement_over_best']:.0%} of the largest disagreement)",
              flush=True)
    if arch == "cpu" or not quick:
        report["lattice_f32"] = bench_lattices(n, n_jacobi=0, n_reference=0, arch=arch,
                                               precision="f32",
                                               engines=("general", "newton"), tols=(1e-3,))
        print("\n".join(_fmt_lattice(report["lattice_f32"])), flush=True)
    if not quick:
        report["finger_study"] = bench_finger_study()
        f = report["finger_study"]
        if "error" in f:
            print(f"  finger study: failed: {f['error']}")
        else:
            print(f"  finger sensitivity study (every variant): cold {f['cold_s']:.1f} s "
                  f"(JIT included; {f['cold_s_incl_python_start']:.1f} s with Python start), "
                  f"warm {f['warm_s']:.1f} s", flush=True)
    if not quick and arch == "cpu":
        for kind, label in (("ga", "planar GA `a`, 2 systematic tests"),
                            ("eea", "estimation–exploration `winslow`, 1+1 runs × 2 tests")):
            report[f"{kind}_throughput"] = t = bench_study_throughput(kind)
            parts = []
            for method in ("relax", "auto"):
                row = t[method]
                rate = (f", {row['evaluations_per_s']:.0f} evaluations/s"
                        if "evaluations_per_s" in row else "")
                parts.append(f"{method} {row['wall_s']:.1f} s{rate}")
            speed = f" ({t['speedup']:.1f}× faster)" if "speedup" in t else ""
            print(f"  {label}: " + "; ".join(parts) + speed, flush=True)
    if getattr(args, "json", None):
        from ..artifacts import write_json
        write_json(args.json, report)
    return 0
