"""Study: ``ti-tendon canonical`` (see docs/canonical.md) — one model's
canonical form, written as a model file (with ``--json`` its report and
``--fig`` a figure), or with ``--group`` the equivalence classes of several
models (``classes.json``, the canonical forms and two figures in a folder).
The CLI only parses; the work is in `ti_tendon.inference.canonical` and
`ti_tendon.inference.similarity`."""
from __future__ import annotations

import sys
from pathlib import Path

from ..artifacts import write_atomic, write_json
from . import units
from ..errors import StudyError
from ..inference.canonical import (canonical_form, canonical_text, check_matches_target,
                                   check_network, roles)
from ..inference.similarity import equivalence_classes, similarity
from ..inference.streams import canonical_heldout, canonical_tests
from ..inference.targets import load_target, target_path
from ..model_file import load_model
from .canonical_figures import fig_canonical, fig_equivalent, fig_similarity


def _out_file(path, what) -> Path:
    p = Path(path)
    if p.is_dir():
        raise StudyError(f"{path}: is a folder, give a file name for {what}")
    if not p.resolve().parent.is_dir():
        raise StudyError(f"{path}: folder does not exist")
    return p


def _load(path):
    return load_model(target_path(path))


def _labels(paths) -> list[str]:
    """Shortest distinct path suffixes (run1/best_after_test_09 vs run2/...)."""
    parts = [Path(p).with_suffix("").parts for p in paths]
    for k in range(1, max(len(p) for p in parts) + 1):
        labels = ["/".join(p[-k:]) for p in parts]
        if len(set(labels)) == len(labels):
            return labels
    return [str(p) for p in paths]


def main(args) -> int:
    """``ti-tendon canonical`` (see docs/canonical.md).  Every input mistake
    raises an `InputError` subclass before any solve."""
    if (args.model is None) == (not args.group):
        raise StudyError("give one MODEL.toml, or --group FILES... (not both)")
    target = load_target(args.target)
    if args.group:
        return _main_group(args, target)
    if args.out is None:
        raise StudyError("--out CANON.toml is required (where to write the canonical form)")
    out = _out_file(args.out, "--out")
    js = _out_file(args.json, "--json") if args.json else None
    fig = _out_file(args.fig, "--fig") if getattr(args, "fig", None) else None
    model = _load(args.model)
    inputs, grounded = roles(model)
    check_network(model, inputs, grounded)
    check_matches_target(model, inputs, grounded, target)
    tests = canonical_tests(target, args.tests, args.n_tests, args.seed)
    kind = args.tests or target.default_tests
    canon, report = canonical_form(model, target, tests, seed=args.seed, test_kind=kind)
    tcanon, _ = canonical_form(target.model, target, tests, check=False, test_kind=kind)
    sim = similarity(canon, tcanon)
    report["similarity_to_target"] = sim
    write_atomic(out, canonical_text(canon, report))
    if fig:
        fig_canonical(fig, model, canon, tcanon, target, tests[0], sim)
    if js:
        write_json(js, {**report, "units": units.CANONICAL_REPORT})     # issue 21
    c, chk = report["counts"], report["check"]
    print(f"{args.model}: {c['strings_in']} strings, {c['strings_removed']} slack in all "
          f"{report['n_tests']} tests, {c['merges']} merged -> {c['strings_out']} strings, "
          f"{c['junctions']} junction(s); check: reactions within "
          f"{chk['max_reaction_difference_N']:.3g} N, input positions within "
          f"{chk['max_input_position_difference_mm']:.3g} mm; similarity to the target's "
          f"canonical form {sim['score']:.3f} ({sim['matched']} matched, {sim['missing']} "
          f"missing, {sim['extra']} extra strings); wrote {out}")
    if not chk["passed"]:
        print(f"ti-tendon: the canonical form does NOT reproduce the model "
              f"({chk['criterion']})", file=sys.stderr)
        return 3
    return 0


def _main_group(args, target) -> int:
    out = Path(args.out) if args.out else Path("results") / f"equivalent-{target.name}"
    if out.exists() and not out.is_dir():
        raise StudyError(f"{out}: is a file, --out names a folder in --group mode")
    from ..artifacts import lock_output_dir
    lock_output_dir(out)                       # another run in it: exit 2 (issue 21)
    models = [_load(p) for p in args.group]
    for m in models:
        inputs, grounded = roles(m)
        check_network(m, inputs, grounded)
        check_matches_target(m, inputs, grounded, target)
    tests = canonical_tests(target, args.tests, args.n_tests, args.seed)
    held = canonical_heldout(target, args.held_out, args.seed)
    labels = _labels(args.group)
    groups = equivalence_classes(models, target, tests, held, agree=args.agree, labels=labels,
                                 progress=lambda msg: print(msg, file=sys.stderr),
                                 test_kind=args.tests or target.default_tests)
    out.mkdir(parents=True, exist_ok=True)
    for k, (c, r) in enumerate(zip(groups["_canonical"], groups["_reports"])):
        write_atomic(out / f"canonical_{k + 1:02d}.toml", canonical_text(c, r))
    fig_equivalent(out / "fig_equivalent.png", groups, target, tests[0])
    fig_similarity(out / "fig_similarity.png", groups)
    write_json(out / "classes.json", {**{k: v for k, v in groups.items() if not k.startswith("_")},
                                      "units": units.CANONICAL_CLASSES})       # issue 21
    print(f"{target.name}: {len(models)} models, canonical forms on {len(tests)} tests, "
          f"function classes: agree within {args.agree:g} on {len(held)} held-out tests")
    for fc in groups["function_classes"]:
        tag = " (different topologies, same function)" if fc["equivalent_topologies"] else ""
        print(f"function class {fc['function_class']}{tag}:")
        for info in groups["models"]:
            if info["function_class"] == fc["function_class"]:
                print(f"  network {info['network_class']:>2}  {info['strings']:>2} strings "
                      f"{info['junctions']:>2} junctions  similarity to target "
                      f"{info['similarity_to_target']:.3f}  held-out max |dR|/|R| "
                      f"{info['heldout_reaction_error']:.4f}  {info['model']}")
    print(f"wrote {out / 'fig_equivalent.png'}, {out / 'fig_similarity.png'}, "
          f"{out / 'classes.json'} and the canonical forms")
    return 0
