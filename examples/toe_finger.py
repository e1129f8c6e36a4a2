"""The toe-region tendon law on a finger case: tensions beside the linear law.

Winslow's rhombus on the index finger (`ti_tendon.finger`), under the paper's
extensor loading, solved twice: every string linear (E = 1000 MPa, the study's
choice) and every string with the toe law (`ti_tendon.physics`: exponential
up to 3 % strain, then the same modulus).  Prints both tension sets and what
changed.

    python examples/toe_finger.py [--posture extended|flexed] [--loading extensor|interosseous|full]
"""
import argparse
import os
import sys

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

import numpy as np

import ti_tendon as tt


def main(argv=None) -> int:
    from ti_tendon.finger import winslow

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--posture", default="flexed", choices=["extended", "flexed"],
                   help="finger posture (default %(default)s)")
    p.add_argument("--loading", default="extensor", choices=["extensor", "interosseous", "full"],
                   help="input tensions of the paper (default %(default)s)")
    args = p.parse_args(argv)
    linear = winslow(args.posture, loading=args.loading)
    toe = linear.with_tendon_law("toe")
    results = {}
    for label, model in (("linear", linear), ("toe", toe)):
        r = tt.solve(model, positions=model.positions)
        results[label] = r
        print(f"{label:6s}: {'converged' if r.converged[0] else 'NOT converged'} in "
              f"{r.iterations[0]} sweeps, residual {r.residual[0]:.2g} N")
    a, b = results["linear"], results["toe"]
    strings = [k for k, e in enumerate(linear.elements) if e.kind == tt.model.STRING]
    print(f"\n{'string':24s} {'linear (N)':>11s} {'toe (N)':>9s} {'strain lin.':>11s} "
          f"{'strain toe':>10s}")
    for k in strings:
        print(f"{linear.elements[k].name:24s} {a.tension[0, k]:11.2f} {b.tension[0, k]:9.2f} "
              f"{a.strain[0, k]:11.2%} {b.strain[0, k]:10.2%}")
    change = np.abs(b.tension[0, strings] - a.tension[0, strings])
    print(f"\nlargest change in tension {change.max():.2f} N, mean {change.mean():.2f} N; "
          f"strains grow {np.nanmedian(b.strain[0, strings] / np.where(a.strain[0, strings] > 0, a.strain[0, strings], np.nan)):.1f}× (median)")
    ok = bool(a.converged[0] and b.converged[0])
    for label, r in results.items():   # each answer balances: Σ reactions + Σ loads = 0
        bal = np.abs(r.reaction[0].sum(axis=0) + r.loads[0].sum(axis=0)).max()
        limit = r.tolerance[0] * r.model.n_nodes
        print(f"checked: {label} Σ reactions + Σ loads = {bal:.1e} N (limit {limit:.1e} N)")
        ok &= bal <= limit
    print("OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
