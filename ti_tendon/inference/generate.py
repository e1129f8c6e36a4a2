"""Generated planar targets: random tension-only networks the inference has
never seen (``ti-tendon explore --targets N --seed S``).

A target (`random_target`) lives in a 100 × 100 mm box whose 5 × 5 grid (25
mm) carries its grounded and input nodes, as every target's must
(`ti_tendon.inference.targets`):

* 2–3 **grounded** nodes on the upper two grid rows (y = 75 or 100 mm), not
  all on one line: two grounds at different x (so they never share a
  vertical line, the degeneracy of ``winslow`` under vertical tests), three
  not collinear;
* 1–3 **inputs** on the bottom row (y = 0), pulled downward: the declared
  random tests are magnitudes uniform in 0.2–1.2 N per input at one angle
  uniform in 250–290° (−y ± 20°);
* 2–6 free **junctions** at random points inside the box (5–95 mm, 10–90 mm
  high), ordered by height;
* 8–16 **strings** (E = 1000 MPa, A = 0.1 mm², rest length = drawn length):
  each input's tendon to a junction, each junction one or two strings up to
  higher junctions or grounds (so every node hangs from the grounds), then
  random extra strings between junctions, or junction to ground, up to the
  drawn count.

The anchors and inputs span the box (some node at x = 0 and one at x = 100).
A draw is kept only if the hidden network reaches equilibrium, with a reaction
at every grounded node, under `CHECK_TESTS` random tests of each test space
(declared and vertical) and passes the
identifiability check (`ti_tendon.inference.identify.check_identifiable`,
reactions and input locations) in both; otherwise it is drawn again from the
same stream.  Deterministic given the seed.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

BOX = 100.0                    # mm
STEP = 25.0                    # mm, the 5 x 5 grid
MODULUS, AREA = 1000.0, 0.1    # MPa, mm² (E·A = 100 N: ~1 % strain under the tests)
MAGNITUDE = (0.2, 1.2)         # N per input
ANGLE = (250.0, 290.0)         # degrees from +x: downward ± 20°
MAX_TRIES = 200
CHECK_TESTS = 1000             # random tests per test space a kept target must survive
                               # (a chosen test leaving a ground unloaded stops a run)

__all__ = ["random_target", "target_toml", "generate_targets", "grounds_ok"]


def grounds_ok(points) -> bool:
    """Grounded nodes (G, 2) not all on one line: two at different x, three not
    collinear (docs above)."""
    p = np.asarray(points, float)
    if len(p) == 2:
        return abs(p[0, 0] - p[1, 0]) > 1e-9
    a, b, c = p[:3]
    return abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])) > 1e-9


def _draw(rng: np.random.Generator) -> dict:
    """One draw of the layout and strings (not yet checked)."""
    xs = np.arange(0.0, BOX + 1e-9, STEP)
    while True:
        n_g = int(rng.integers(2, 4))
        n_in = int(rng.integers(1, 4))
        top = [(x, y) for y in (BOX - STEP, BOX) for x in xs]
        g = [top[i] for i in rng.choice(len(top), n_g, replace=False)]
        ins = [(float(x), 0.0) for x in rng.choice(xs, n_in, replace=False)]
        allx = [p[0] for p in g + ins]
        if grounds_ok(g) and min(allx) == 0.0 and max(allx) == BOX and any(
                p[1] == BOX for p in g):
            break
    n_j = int(rng.integers(2, 7))
    junc = np.column_stack([rng.uniform(5.0, 95.0, n_j), rng.uniform(10.0, 90.0, n_j)])
    junc = junc[np.argsort(junc[:, 1])]                       # low to high
    nodes = ([("g%d" % k, p, True) for k, p in enumerate(g)]
             + [("in%d" % k, p, False) for k, p in enumerate(ins)]
             + [("j%d" % k, tuple(p), False) for k, p in enumerate(junc)])
    idx = {nm: i for i, (nm, _, _) in enumerate(nodes)}
    pos = {nm: np.array(p, float) for nm, p, _ in nodes}
    strings = set()
    for k in range(n_in):                                     # tendons: input → junction
        j = int(rng.integers(0, max(1, n_j // 2 + 1)))        # a low junction
        strings.add(("in%d" % k, "j%d" % j))
    for k in range(n_j):                                      # every junction hangs
        higher = ["j%d" % m for m in range(k + 1, n_j)] + ["g%d" % m for m in range(n_g)]
        for up in rng.choice(higher, min(len(higher), int(rng.integers(1, 3))), replace=False):
            strings.add(("j%d" % k, str(up)))
    target_n = int(rng.integers(8, 17))
    pool = [("j%d" % a, "j%d" % b) for a in range(n_j) for b in range(a + 1, n_j)]
    pool += [("j%d" % a, "g%d" % b) for a in range(n_j) for b in range(n_g)]
    rng.shuffle(pool)
    for s in pool:
        if len(strings) >= target_n:
            break
        strings.add(tuple(s))
    strings = sorted(strings, key=lambda s: (idx[s[0]], idx[s[1]]))
    return {"nodes": nodes, "strings": strings, "pos": pos, "inputs": [n for n, _, f in nodes
            if n.startswith("in")], "grounded": [n for n, _, f in nodes if f]}


def target_toml(draw: dict, name: str) -> str:
    """The draw as a target file (TOML text)."""
    lines = [f"# Generated planar target (ti_tendon.inference.generate): {name}",
             f'name = "{name}"', ""]
    for nm, p, fixed in draw["nodes"]:
        lines += ["[[nodes]]", f'name = "{nm}"',
                  f"position = [{float(p[0])!r}, {float(p[1])!r}]"]
        if fixed:
            lines.append("fixed = true")
        lines.append("")
    for a, b in draw["strings"]:
        lines += ["[[strings]]", f'name = "{a}_{b}"', f'nodes = ["{a}", "{b}"]',
                  f"modulus = {MODULUS!r}", f"area = {AREA!r}", ""]
    q = lambda names: "[" + ", ".join(f'"{n}"' for n in names) + "]"
    lines += ["[inference]", f"inputs = {q(draw['inputs'])}",
              f"grounded = {q(draw['grounded'])}", 'tests = "random"',
              f"lattice = {{ modulus = {MODULUS!r}, area = {AREA!r} }}",
              f"random = {{ magnitude = [{MAGNITUDE[0]!r}, {MAGNITUDE[1]!r}], "
              f"angle = [{ANGLE[0]!r}, {ANGLE[1]!r}], downward = true }}", ""]
    return "\n".join(lines)


def _accept(path: Path) -> bool:
    """Equilibrium under random tests of both spaces and identifiable in both."""
    from ..errors import ModelError, StudyError
    from .identify import check_identifiable
    from .targets import load_target

    try:
        t = load_target(path)
        for space in ("declared", "vertical"):
            tests = t.random_tests(np.random.default_rng(0), CHECK_TESTS, space)
            t.observe(tests)          # raises without equilibrium or with a ground unloaded
            check_identifiable(t, tests[:3], locations=True)
    except (ModelError, StudyError, ValueError):
        return False
    return True


def random_target(rng: np.random.Generator, name: str, path) -> Path:
    """Draw until a target passes `_accept`; write it to ``path``; return it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(MAX_TRIES):
        d = _draw(rng)
        path.write_text(target_toml(d, name))
        if _accept(path):
            return path
    path.unlink(missing_ok=True)
    raise RuntimeError(f"no acceptable target in {MAX_TRIES} draws")


def generate_targets(n: int, seed: int, folder) -> list[Path]:
    """``n`` targets ``gen-S-KK`` in ``folder`` (KK = 0..n−1), target k from
    ``SeedSequence(seed, spawn_key=(7, k))`` so target k is the same whatever
    ``n`` is.  A file already there is kept (resume) if it passes the checks."""
    folder = Path(folder)
    out = []
    for k in range(int(n)):
        name = f"gen-{int(seed)}-{k:02d}"
        path = folder / f"{name}.toml"
        if not (path.exists() and _accept(path)):
            rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(7, k)))
            random_target(rng, name, path)
        out.append(path)
    return out
