"""Runs replayed into one rerun recording built for comparison: the settings that differ and a
legend on top, one 3D view per run side by side, and one plot per quantity with a line per run
(in the run's colour, shares on 0–1 axes), all on a shared ``diffusion_step`` timeline."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from cgdf.runlog import paths
from cgdf.runlog.marker import gripper_strips, marker_polyline
from cgdf.runlog.rerun_log import TIMELINE, log_object, region_colour
from explorer.colours import MODES, EnergyScale, colour_name, status_colours, status_legend
from explorer.runs import Run, settings_table
from explorer.stats import SHARES, RunStats

NOISE_TIMELINE = "noise_level"
PLOTS = {"e_full_mean": "e′ (mean)", "e_part_mean": "e″ (mean)", "on_target": "on target",
         "kept": "kept (e under δ)", "colliding": "colliding with the object",
         "region_distance": "center to region (m)", "surface_distance": "center to surface (m)",
         "active_part": "part branch active"}
"""The plots below the 3D views: series name → title."""


@dataclass(frozen=True)
class Track:
    """A grasp followed over all steps: ``region`` ``None`` means that index in every region."""

    grasp: int
    region: int | None = None

    @classmethod
    def parse(cls, text: str) -> "Track":
        """``12`` (grasp 12 of every region) or ``1:12`` (grasp 12 of region 1)."""
        try:
            if ":" in text:
                r, g = text.split(":", 1)
                track = cls(int(g), int(r))
            else:
                track = cls(int(text))
        except ValueError:
            raise ValueError(f"--track: expected GRASP or REGION:GRASP (integers), got "
                             f"{text!r}") from None
        if track.grasp < 0 or (track.region is not None and track.region < 0):
            raise ValueError(f"--track: indices must be >= 0, got {text!r}")
        return track

    def __str__(self) -> str:
        """The form :meth:`parse` reads."""
        return str(self.grasp) if self.region is None else f"{self.region}:{self.grasp}"


@dataclass
class RecordingOptions:
    colour: str = "status"
    """``status`` (final status of each grasp) or ``energy`` (e′ on one scale)."""
    marker_every: int = 1
    tracks: list[Track] = field(default_factory=list)


def build_recording(runs: list[Run], stats: list[RunStats], options: RecordingOptions,
                    out: str | os.PathLike | None = None, *, spawn: bool = False):
    """The recording of ``runs`` (saved to ``out`` with its blueprint, or sent to a spawned
    viewer); returns the stream, still open."""
    import rerun as rr

    if options.colour not in MODES:
        raise ValueError(f"colour: expected one of {MODES}, got {options.colour!r}")
    if options.marker_every < 1:
        raise ValueError(f"--marker-every must be >= 1, got {options.marker_every}")
    tracked = [_tracked(run, options.tracks) for run in runs]
    stream = rr.RecordingStream("cgdf_explore")
    bp = blueprint(runs, stats, any(tracked))
    if out is not None:
        stream.save(str(out), default_blueprint=bp)
    if spawn:
        stream.spawn(default_blueprint=bp)
    scale = EnergyScale.over([s.e_full for r in runs for s in r.log.steps])
    align = len({len(r.log.steps) for r in runs}) > 1
    stream.log("settings", rr.TextDocument(settings_table(runs), media_type="text/markdown"),
               static=True)
    stream.log("legend", rr.TextDocument(legend(runs, options, scale, align),
                                         media_type="text/markdown"), static=True)
    for run, st, track in zip(runs, stats, tracked):
        _replay(stream, run, st, options, scale, track, align)
    return stream


def blueprint(runs: list[Run], stats: list[RunStats], tracks: bool):
    """A 3D view per run side by side over a grid of plots; beside them the settings that
    differ, the legend and each run's full metadata."""
    import rerun.blueprint as rrb

    views = rrb.Horizontal(*[rrb.Spatial3DView(origin=f"/{r.key}", name=r.label,
                                               contents=[f"$origin/{p}/**" for p in
                                                         ("object", "grasps", "final", "track")])
                             for r in runs])
    plots = [_plot(runs, name, title) for name, title in PLOTS.items()
             if any(np.isfinite(s.series[name]).any() for s in stats)]
    if tracks:
        plots.append(rrb.TimeSeriesView(origin="/", name="tracked grasps: e′ and e″",
                                        contents=[f"/{r.key}/track/**" for r in runs],
                                        plot_legend=rrb.PlotLegend(visible=False)))
    docs = rrb.Tabs(*[rrb.TextDocumentView(origin=f"/{r.key}/run", name=f"{r.label}: run")
                      for r in runs])
    side = rrb.Vertical(rrb.TextDocumentView(origin="/settings", name="settings"),
                        rrb.TextDocumentView(origin="/legend", name="legend"), docs,
                        row_shares=[3, 3, 2])
    main = rrb.Vertical(views, rrb.Grid(*plots, grid_columns=4), row_shares=[3, 2])
    return rrb.Blueprint(rrb.Horizontal(main, side, column_shares=[4, 1]), collapse_panels=True)


def legend(runs: list[Run], options: RecordingOptions, scale: EnergyScale, align: bool) -> str:
    thresholds = {r.log.metadata.get("threshold") for r in runs}
    threshold = thresholds.pop() if len(thresholds) == 1 else None  # one δ, or none to show
    lines = ["## Runs", ""]
    lines += [f"- {colour_name(r.colour)}: **{r.label}**" for r in runs]
    lines += ["", "(each run's colour in every plot and for its tracks)"]
    lines += ["", "## Markers", "",
              status_legend() if options.colour == "status" else scale.legend(threshold),
              "", "Hover a gripper to see its region, index and energies at the step.",
              _regions_line(runs),
              "Final arm sets: thick, yellow, `final/sets/<rank>` (1 = best); hover for their "
              "grasps and energy."]
    if options.tracks:
        lines += ["", "Tracked grasps: their center paths over all steps in the run's colour; "
                      "energies in the 'tracked grasps' plot."]
    lines += ["", "## Timeline", "",
              "Runs differ in step count: the `noise_level` timeline (1000 · (1 − k)) aligns "
              "them by noise level." if align else "All runs share one `diffusion_step` grid."]
    return "\n".join(lines)


def _regions_line(runs: list[Run]) -> str:
    widest = max(runs, key=lambda r: len(r.log.regions))
    if not widest.log.regions:
        return "No target regions (unconstrained)."
    return "Regions (points): " + ", ".join(
        f"{colour_name(region_colour(i))} {region_label(widest, i)}"
        for i in range(len(widest.log.regions))) + "."


def region_label(run: Run, i: int) -> str:
    """``region_1 (legs)``: the key, with the region's own name when it has one."""
    key = paths.region_key(i)
    names = run.log.region_names
    name = names[i] if i < len(names) else key
    return key if name == key else f"{key} ({name})"


def _plot(runs: list[Run], name: str, title: str):
    import rerun.blueprint as rrb

    axis = rrb.ScalarAxis(range=(0.0, 1.0), zoom_lock=True) if name in SHARES else None
    # No legend box (it covers the curves): each run's colour is in the legend document.
    return rrb.TimeSeriesView(origin="/", name=title,
                              contents=[f"/{r.key}/stats/{name}" for r in runs], axis_y=axis,
                              plot_legend=rrb.PlotLegend(visible=False))


def _replay(stream, run: Run, st: RunStats, options: RecordingOptions, scale: EnergyScale,
            tracks: list[tuple[int, int]], align: bool) -> None:
    import rerun as rr

    log = run.log
    base = f"/{run.key}"
    log_object(stream, base, log.cloud, log.regions, log.mesh_vertices, log.mesh_faces)
    stream.log(f"{base}/run", rr.TextDocument(_run_text(run), media_type="text/markdown"),
               static=True)
    _series(stream, run, st, align)
    polyline = None if log.gripper_segments is None else marker_polyline(log.gripper_segments)
    for i, s in enumerate(log.steps):
        _set_time(stream, s.step, s.k, align)
        if polyline is not None and s.step % options.marker_every == 0:
            _markers(stream, run, s, polyline, st, options.colour, scale)
        for r, g in tracks:
            stream.log(f"{base}/track/{paths.region_key(r)}/grasp_{g}",
                       rr.Points3D(st.centers[i, r, g], radii=0.006, colors=run.colour,
                                   labels=f"{paths.region_key(r)} grasp {g}"))
    _tracks(stream, run, st, tracks, align)
    if log.final is not None and polyline is not None:
        _set_time(stream, len(log.steps), log.steps[-1].k if log.steps else 0.0, align)
        _final(stream, base, run, st, polyline)
    stream.reset_time()


def _set_time(stream, step: int, k: float, align: bool) -> None:
    stream.set_time(TIMELINE, sequence=int(step))
    if align:
        stream.set_time(NOISE_TIMELINE, sequence=int(round(1000 * (1 - k))))


def _send(stream, entity: str, st: RunStats, values: np.ndarray, align: bool) -> None:
    """One scalar per step where ``values`` is finite, as one column send."""
    import rerun as rr

    finite = np.isfinite(values)
    indexes = [rr.TimeColumn(TIMELINE, sequence=st.steps[finite])]
    if align:
        noise = np.round(1000 * (1 - st.k[finite])).astype(np.int64)
        indexes.append(rr.TimeColumn(NOISE_TIMELINE, sequence=noise))
    stream.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values[finite]))


def _series(stream, run: Run, st: RunStats, align: bool) -> None:
    """Every per-step series as one column send, named and coloured by the run."""
    import rerun as rr

    for name, values in st.series.items():
        if not np.isfinite(values).any():
            continue
        entity = f"/{run.key}/stats/{name}"
        stream.log(entity, rr.SeriesLines(colors=run.colour, names=run.label, widths=2.0),
                   static=True)
        _send(stream, entity, st, values, align)


def _markers(stream, run: Run, s, polyline, st: RunStats, mode: str,
             scale: EnergyScale) -> None:
    import rerun as rr

    base = f"/{run.key}"
    for r in range(s.object_from_grasp.shape[0]):
        where = f"{run.label} · {region_label(run, r)}"
        if mode == "status" and st.status is not None:
            colours = status_colours(st.status[r])
        else:
            colours = scale.colours(s.e_full[r])
        labels = [f"{where} grasp {g} · e′ {ef:.3f} · e″ {ep:.3f}"
                  for g, (ef, ep) in enumerate(zip(s.e_full[r].tolist(), s.e_part[r].tolist()))]
        stream.log(f"{base}/{paths.region_grasps(r)}/{paths.MARKERS}", rr.LineStrips3D(
            gripper_strips(s.object_from_grasp[r], polyline), colors=colours, labels=labels,
            show_labels=False, radii=0.0008))


def _tracks(stream, run: Run, st: RunStats, tracks, align: bool) -> None:
    import rerun as rr

    for r, g in tracks:
        base = f"/{run.key}/track/{paths.region_key(r)}/grasp_{g}"
        stream.log(f"{base}/path", rr.LineStrips3D([st.centers[:, r, g]], colors=run.colour,
                                                   radii=0.0015), static=True)
        for name in ("e_full", "e_part"):
            values = np.array([getattr(s, name)[r, g] for s in run.log.steps], np.float64)
            if not np.isfinite(values).any():
                continue
            stream.log(f"{base}/{name}", rr.SeriesLines(
                colors=run.colour, names=f"{run.label} {paths.region_key(r)}:{g} "
                                         f"{'e′' if name == 'e_full' else 'e″'}"), static=True)
            _send(stream, f"{base}/{name}", st, values, align)


def _final(stream, base: str, run: Run, st: RunStats, polyline) -> None:
    import rerun as rr

    end = run.log.final
    for r in range(end.object_from_grasp.shape[0]):
        kept = np.flatnonzero(end.kept[r])
        colours = (status_colours(st.status[r][kept]) if st.status is not None
                   else [40, 200, 80])
        stream.log(f"{base}/{paths.region_final(r)}", rr.LineStrips3D(
            gripper_strips(end.object_from_grasp[r][kept], polyline), colors=colours,
            labels=[f"{paths.region_key(r)} grasp {g} (kept)" for g in kept], show_labels=False,
            radii=0.001))
    for rank, (grasps, energy) in enumerate(zip(end.set_grasps, end.set_energy), start=1):
        poses = np.stack([end.object_from_grasp[r, g] for r, g in enumerate(grasps)])
        names = ", ".join(f"{paths.region_key(r)}:{g}" for r, g in enumerate(grasps))
        stream.log(f"{base}/final/sets/{rank}", rr.LineStrips3D(
            gripper_strips(poses, polyline), colors=[250, 200, 30], radii=0.002,
            labels=[f"set {rank} ({names}) · E {energy:.3f}"] * len(poses), show_labels=False))


def _tracked(run: Run, tracks: list[Track]) -> list[tuple[int, int]]:
    """``(region, grasp)`` pairs of ``tracks`` in ``run``; indices out of range are errors."""
    if not tracks or not run.log.steps:
        return []
    n_regions, n_grasps = run.log.steps[0].e_full.shape
    out = []
    for t in tracks:
        regions = range(n_regions) if t.region is None else [t.region]
        for r in regions:
            if r >= n_regions or t.grasp >= n_grasps:
                raise ValueError(f"--track {t}: run {run.label} has {n_regions} region(s) of "
                                 f"{n_grasps} grasps")
            out.append((r, t.grasp))
    return list(dict.fromkeys(out))


def _run_text(run: Run) -> str:
    import json

    meta = {**run.log.metadata, "file": str(run.log.path)}
    return f"# {run.label}\n\n" + "\n".join(f"- **{k}**: `{json.dumps(v)}`"
                                            for k, v in meta.items())
