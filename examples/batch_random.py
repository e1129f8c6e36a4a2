"""Solve 10,000 random networks of one structure from Python, in one call, and plot them.

The structure: two junctions hung from three anchors by seven strings (a planar
fan).  Every network gets its own rest lengths (±3 % around the drawing) and a
load of its own direction and size on the lower junction — a Monte-Carlo
study of how the load's direction routes tension through the fan.  One
`ti_tendon.solve` call solves the whole batch (Newton, one network per thread).

    python examples/batch_random.py [--n 10000] [--out batch_random.png]
"""
import argparse
import os
import sys
import time

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

import numpy as np

import ti_tendon as tt


def build():
    b = tt.ModelBuilder("fan")
    for k, px in enumerate((-60.0, 0.0, 60.0)):
        b.add_node(f"anchor{k}", [px, 0.0], fixed=True)
    b.add_node("upper", [-5.0, -35.0])
    b.add_node("lower", [8.0, -70.0])
    for k in range(3):
        b.add_string(f"up{k}", f"anchor{k}", "upper", modulus=1000.0, radius=0.5)
        b.add_string(f"lo{k}", f"anchor{k}", "lower", modulus=1000.0, radius=0.5)
    b.add_string("link", "upper", "lower", modulus=1000.0, radius=0.5)
    b.add_load("lower", [0.0, -10.0])
    return b.finalize()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=10_000, help="networks (default 10000)")
    p.add_argument("--out", default="batch_random.png", help="figure (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    args = p.parse_args(argv)
    model = build()
    rng = np.random.default_rng(args.seed)
    rest = model.named_rest_lengths()[None] * rng.uniform(0.97, 1.03, (args.n, model.n_elements))
    angle = rng.uniform(-np.pi, 0.0, args.n)            # downward half-plane
    size = rng.uniform(2.0, 20.0, args.n)
    loads = np.zeros((args.n, model.n_user_nodes, 3))
    lower = model.node_index("lower")
    loads[:, lower, 0] = size * np.cos(angle)
    loads[:, lower, 1] = size * np.sin(angle)
    tt.solve(model, rest_length=rest[:2], loads=loads[:2])          # compile
    t0 = time.perf_counter()
    r = tt.solve(model, rest_length=rest, loads=loads)
    seconds = time.perf_counter() - t0
    print(f"{args.n} networks solved in {seconds:.2f} s ({args.n / seconds:,.0f} per second, "
          f"{r.method}); converged {r.converged.mean():.1%}")
    # Σ reactions + Σ loads = −(the free nodes' unbalanced forces): each ≤ the tolerance
    balance = np.linalg.norm(r.reaction.sum(axis=1) + r.loads.sum(axis=1), axis=1)
    worst = (balance / (2 * r.tolerance)).max()
    print(f"checked: |Σ reactions + Σ loads| ≤ {worst:.2f} × (2 free nodes × tolerance) "
          f"in every network (limit 1)")
    slack = r.slack.sum(axis=1)
    print("slack strings per network: " + ", ".join(
        f"{k}: {np.mean(slack == k):.0%}" for k in range(slack.max() + 1) if np.any(slack == k)))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    names = model.element_names
    deg = np.degrees(angle)
    for k, name in enumerate(names):
        if name.startswith("lo") or name == "link":
            axes[0].scatter(deg, r.tension[:, k] / size, s=2, alpha=0.35, label=name)
    axes[0].set_xlabel("load direction (degrees from +x; −90 = straight down)")
    axes[0].set_ylabel("tension / load magnitude")
    axes[0].set_title("How the load's direction routes tension")
    axes[0].legend(markerscale=5, fontsize=8)
    counts = np.bincount(slack, minlength=len(names) + 1)
    axes[1].bar(np.arange(counts.size), counts / args.n)
    axes[1].set_xlabel("slack strings in the network")
    axes[1].set_ylabel("share of networks")
    axes[1].set_title(f"{args.n} random fans")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    ok = r.converged.all() and worst <= 1.0
    print("OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
