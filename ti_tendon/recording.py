"""Rerun recordings of networks: each element its own entity, coloured and
sized by tension, its tension a time series, a colour legend in newtons.

Entity layout (``prefix`` default ``network``; element names escaped):
  {prefix}/strings/<name>   LineStrips3D, one strip per string (particles included),
                            label "<name>: <T> N"
  {prefix}/rods/<name>      LineStrips3D
  {prefix}/bones/<name>     Capsules3D
  {prefix}/fixed            Points3D at grounded nodes
  {prefix}/nodes            Points3D at free user nodes
  {prefix}/loads            Arrows3D (1 mm per `arrow_scale` N)
  tension/<name>            Scalars, the element's tension (N) — for the default
                            prefix; ``tension_<prefix>/<name>`` for any other (or
                            the caller's ``tension_path``)
  contact/<bone>            Scalars, the magnitude of the force the strings press
                            onto the bone (N; `Result.bone_contact_force`) — for the
                            default prefix; ``contact_<prefix>/<bone>`` for any
                            other (or the caller's ``contact_path``)
  legend/<prefix>           EncodedImage, the colour bar (N) of that prefix's scale
                            (or of the caller's ``legend``)
  residual                  Scalars (N), `record_solve` only
Timelines: ``sweep`` (relaxation sweeps, `record_solve`) and whatever the
caller sets (``case``, ``generation``, ``sample`` …): every scalar is logged on
the recording's current time, so a tension can be plotted across cases.
Tension colours use one scale given by the caller (``tension_max``) so cases
can be compared; the legend is re-logged only when that scale changes.

Modelling choices of the picture: a segmented string's tension is the mean
over its segments (what the JSON reports); grey means slack (tension ≤ 0).
"""
from __future__ import annotations

import functools

import numpy as np

from .model import BONE, ROD
from .results import sampled_path

SLACK_RGB = (150, 150, 150)
# blue → teal → yellow → red at 0, ⅓, ⅔, 1 × the scale's maximum: every step between
# stops stays saturated (a straight blue → yellow blend passes through grey, which
# read as "slack" at a quarter of the maximum)
_STOPS = np.array([[40, 90, 220], [0, 175, 190], [250, 210, 40], [220, 30, 30]], float)


def tension_root(prefix: str = "network") -> str:
    """Where `log_network` puts the tension series of ``prefix``'s elements."""
    return "tension" if prefix == "network" else f"tension_{prefix}"


def contact_root(prefix: str = "network") -> str:
    """Where `log_network` puts the bone contact-force series (N) of ``prefix``."""
    return "contact" if prefix == "network" else f"contact_{prefix}"


def tension_views(prefix: str = "network", name: str = "tension (N)") -> list:
    """Blueprint views to put beside a 3-D view of ``prefix``: the per-element
    tension plot and the colour legend (for studies that build their own layout)."""
    import rerun.blueprint as rrb

    return [rrb.TimeSeriesView(origin=f"/{tension_root(prefix)}", name=name),
            rrb.Spatial2DView(origin=f"/legend/{prefix}", name="tension colours")]


def new_recording(app_id: str, path, blueprint: bool = True, residual: bool = False):
    """A `rerun.RecordingStream` that saves to ``path`` (no viewer needed),
    with a blueprint showing the 3-D view beside the tension plot, the colour
    legend (and the residual plot when ``residual``)."""
    import rerun as rr
    import rerun.blueprint as rrb

    rec = rr.RecordingStream(app_id)
    rec.save(str(path))
    if blueprint:
        side = tension_views()
        if residual:
            side.insert(1, rrb.TimeSeriesView(origin="/residual", name="residual (N)"))
        rec.send_blueprint(rrb.Blueprint(
            rrb.Horizontal(rrb.Spatial3DView(origin="/", name="network", contents="/network/**"),
                           rrb.Vertical(*side, row_shares=[3, 2, 1] if residual else [3, 1]),
                           column_shares=[3, 2]),
            collapse_panels=True))
    return rec


def tension_colors(tension: np.ndarray, tension_max: float) -> np.ndarray:
    """RGBA uint8 per tension: grey when slack, then blue → yellow → red at ``tension_max``."""
    t = np.clip(np.asarray(tension, float).reshape(-1) / max(tension_max, 1e-12), 0.0, 1.0)
    u = t * (len(_STOPS) - 1)
    lo = np.minimum(u.astype(int), len(_STOPS) - 2)
    w = (u - lo)[:, None]
    rgb = _STOPS[lo] * (1 - w) + _STOPS[lo + 1] * w
    rgb[np.asarray(tension) <= 0] = SLACK_RGB
    return np.concatenate([rgb, np.full((len(t), 1), 255)], axis=1).astype(np.uint8)


@functools.lru_cache(maxsize=32)
def tension_legend_png(tension_max: float) -> bytes:
    """A small PNG colour bar of `tension_colors` from 0 to ``tension_max`` N,
    with the slack colour beside it."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.patches import Patch

    tmax = max(float(tension_max), 1e-12)
    cmap = ListedColormap(tension_colors(np.linspace(tmax / 512, tmax, 256), tmax)[:, :3] / 255)
    fig, ax = plt.subplots(figsize=(1.5, 2.6), dpi=100)
    fig.subplots_adjust(left=0.15, right=0.45, top=0.9, bottom=0.14)
    fig.colorbar(matplotlib.cm.ScalarMappable(Normalize(0, tmax), cmap), cax=ax)
    ax.set_title("tension (N)", fontsize=9)
    ax.tick_params(labelsize=8)
    fig.legend(handles=[Patch(color=np.array(SLACK_RGB) / 255, label="slack (0 N)")],
               loc="lower left", bbox_to_anchor=(0.05, 0.0), fontsize=8, frameon=False,
               handlelength=1.2, borderaxespad=0.2)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _quat_z_to(d: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) rotating +z onto each direction in d (n, 3)."""
    z = np.array([0.0, 0.0, 1.0])
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    axis = np.cross(z, d)
    w = 1.0 + d @ z
    q = np.concatenate([axis, w[:, None]], axis=1)
    flip = w < 1e-9
    q[flip] = [1.0, 0.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _log_legend(rec, prefix: str, tmax: float) -> None:
    """The colour bar of ``prefix``, logged again only when its scale changes."""
    import rerun as rr

    shown = getattr(rec, "_ti_tendon_legend", None)
    if shown is None:
        shown = {}
        rec._ti_tendon_legend = shown
    key = float(f"{tmax:.6g}")
    if shown.get(prefix) == key:
        return
    shown[prefix] = key
    rec.log(f"legend/{prefix}", rr.EncodedImage(contents=tension_legend_png(key),
                                                media_type="image/png"))


def log_network(rec, result, b: int = 0, *, prefix: str = "network",
                tension_max: float | None = None, positions: np.ndarray | None = None,
                tension: np.ndarray | None = None, string_radius: float = 0.4,
                arrow_scale: float = 2.0, tension_series: bool = True,
                tension_path: str | None = None, contact_path: str | None = None,
                legend: str | None = None, state=None) -> None:
    """Log network ``b`` of a `Result` at the recording's current time (see the
    module docstring for the entities).

    ``result`` needs ``.model`` and ``.loads`` (and ``.positions``/``.tension``
    unless given).  ``positions`` (N, 3) / ``tension`` (n_elements,) override
    the result's (for snapshots during relaxation; ``state``: the snapshot's
    `State`, whose bridge points give exact strings' paths).  ``tension_max`` (N): the
    colour scale (default: this network's largest tension).  Strip radius grows
    with tension.  ``tension_series``: also log each element's tension as a
    scalar under ``tension_path`` (default `tension_root` (prefix)), each bone's
    contact force magnitude (N) under ``contact_path`` (default `contact_root`
    (prefix); only for the result's own positions, not for ``positions``
    snapshots, and only when the result has ``bone_contact_force``) and the
    colour legend under ``legend/<legend or prefix>``.
    """
    import rerun as rr

    m = result.model
    pos = np.asarray(result.positions[b] if positions is None else positions, float)
    ten = np.asarray(result.tension[b] if tension is None else tension, float)
    tmax = float(np.max(ten, initial=0.0)) if tension_max is None else float(tension_max)
    scale = max(tmax, 1e-12)
    esc = rr.escape_entity_path_part
    colors = tension_colors(ten, tmax)
    # each network's own bone radii (a batch may hold fingers of several sizes)
    radii = result.radii(b) if hasattr(result, "radii") else m.bone_radius
    # (exact strings: the path over the bones, as a result's JSON has it)
    own = getattr(result, "state", None) if positions is None else state
    snap = 0 if positions is not None else b
    exact = getattr(result, "string_length", None) is not None
    for k, e in enumerate(m.elements):
        name = esc(e.name)
        if e.kind == BONE:
            continue
        group = "rods" if e.kind == ROD else "strings"
        rad = string_radius * (0.4 + 1.6 * np.clip(ten[k] / scale, 0, 1))
        strip = sampled_path(m, pos, radii, own, snap, k) if exact else pos[m.paths[k]]
        rec.log(f"{prefix}/{group}/{name}", rr.LineStrips3D(
            [strip], colors=colors[k:k + 1], radii=[rad],
            labels=[f"{e.name}: {ten[k]:.3g} N"], show_labels=False))
    for j, bname in enumerate(m.bone_names):
        a = pos[m.bone_nodes[j, 0]]
        d = pos[m.bone_nodes[j, 1]] - a
        rec.log(f"{prefix}/bones/{esc(bname)}", rr.Capsules3D(
            lengths=[np.linalg.norm(d)], radii=[radii[j]], translations=[a],
            quaternions=_quat_z_to(d[None]), colors=[[230, 220, 200, 120]], labels=[bname]))
    if tension_series:
        root = tension_path or tension_root(prefix)
        for k, e in enumerate(m.elements):
            if e.kind != BONE:
                rec.log(f"{root}/{esc(e.name)}", rr.Scalars(float(ten[k])))
        contact = getattr(result, "bone_contact_force", None) if positions is None else None
        if contact is not None and len(m.bone_names):
            croot = contact_path or contact_root(prefix)
            force = np.linalg.norm(np.asarray(contact[b], float), axis=1)
            for j, bname in enumerate(m.bone_names):
                rec.log(f"{croot}/{esc(bname)}", rr.Scalars(float(force[j])))
        _log_legend(rec, legend or prefix, tmax)
    fixed = np.nonzero(m.fixed[: m.n_user_nodes])[0]
    free = np.nonzero(~m.fixed[: m.n_user_nodes])[0]
    if fixed.size:
        rec.log(f"{prefix}/fixed", rr.Points3D(pos[fixed], radii=1.0, colors=[[30, 30, 30]],
                                               labels=[m.node_names[i] for i in fixed]))
    if free.size:
        rec.log(f"{prefix}/nodes", rr.Points3D(pos[free], radii=0.6, colors=[[90, 160, 90]],
                                               labels=[m.node_names[i] for i in free]))
    loads = np.asarray(result.loads[b], float)
    loaded = np.nonzero(np.linalg.norm(loads, axis=1) > 0)[0]
    if loaded.size:
        rec.log(f"{prefix}/loads", rr.Arrows3D(
            origins=pos[loaded], vectors=loads[loaded] / arrow_scale,
            colors=[[200, 40, 160]], labels=[f"{np.linalg.norm(loads[i]):.3g} N" for i in loaded]))


FRAMES_MIN, FRAMES_MAX = 20, 200     # frames per recorded relaxation (the target range)


def record_solve(path, model, app_id: str = "ti-tendon", every: int = 0, **solve_kw):
    """Solve ``model`` (network 0 of the batch) and record its relaxation on the
    ``sweep`` timeline: the start (sweep 0), a frame every ``every`` sweeps, and
    the answer; each frame the network, every element's tension, and the
    residual (N).  Returns the `Result` of the recorded solve.

    ``every`` = 0 (default) adapts the interval so a relaxation of N sweeps
    gets about ``min(N, 100)`` frames (every sweep when N ≤ 100): a first
    solve at ~1 frame per 200 sweeps is kept if it already has
    ``FRAMES_MIN`` frames, otherwise (short relaxations, cheap) the model is
    solved again with ``every = max(1, N // 100)``.  More than ``FRAMES_MAX``
    frames are thinned evenly.  The recording uses only the public
    ``solve(callback=…, callback_every=…)`` contract."""
    import rerun as rr
    from .solver import solve

    def run(interval):
        frames = []

        def snapshot(sweep, state, residual, tension):
            named = np.zeros(model.n_elements)
            np.add.at(named, model.owner, tension[0])
            named /= np.bincount(model.owner, minlength=model.n_elements)
            frames.append((int(sweep), state.positions[0].copy(), float(residual[0]), named,
                           state.take([0])))

        return solve(model, callback=snapshot, callback_every=interval, **solve_kw), frames

    if every:
        result, frames = run(int(every))
    else:
        max_iter = solve_kw.get("max_iter", 200_000)
        result, frames = run(max(1, min(max_iter, 20_000) // 100))
        sweeps = int(result.iterations[0])
        if sweeps // max(1, min(max_iter, 20_000) // 100) < FRAMES_MIN:
            result, frames = run(max(1, sweeps // 100))
    end = int(result.iterations[0])
    frames = [f for f in frames if 0 < f[0] < end]
    if len(frames) > FRAMES_MAX:
        keep = np.unique(np.linspace(0, len(frames) - 1, FRAMES_MAX).round().astype(int))
        frames = [frames[i] for i in keep]
    start = solve(model, **dict(solve_kw, max_iter=0))      # the state before any sweep
    rec = new_recording(app_id, path, residual=True)
    tmax = float(max(np.max(result.tension[0], initial=0.0),
                     np.max(start.tension[0], initial=0.0)))
    for sweep, pos, res, ten, st in [(0, start.positions[0], float(start.residual[0]),
                                      start.tension[0], start.state.take([0]))] + frames:
        rec.set_time("sweep", sequence=sweep)
        log_network(rec, result, 0, positions=pos, tension=ten, tension_max=tmax, state=st)
        rec.log("residual", rr.Scalars(res))
    rec.set_time("sweep", sequence=end)
    log_network(rec, result, 0, tension_max=tmax)
    rec.log("residual", rr.Scalars(float(result.residual[0])))
    rec.flush()
    rec.disconnect()            # closes the file sink: the .rrd is complete on return
    return result
