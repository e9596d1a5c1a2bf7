"""Actuator sizing studies: grids or Latin hypercubes of lock-step co-simulations.

A sweep file (TOML) names the axes and how to sample them:

    [sweep]
    method = "grid"            # or "lhs" (then each axis is [low, high] and `samples` points are drawn)
    samples = 16
    seed = 1
    duration = 4.0             # simulated seconds per point
    controller = "inprocess"   # or "process" (the separate controller process over the bus)
    target_amplitude = 0.05    # RMS/c_r, for the recommendation
    [axes]
    gamma = [-8e12, -3e13, -8e13]
    force_limit = [0.02, 1.0]
    sample_rate = [5000]       # Hz; without this axis, the run default (5000)
    delay_samples = [0, 4]
    speed_offset_rpm = [2.0, 5.0]
    "bearing.length" = [0.02]  # any scenario parameter, SI units

Each point is seeded and cached under a hash of its inputs, so an interrupted sweep resumes where it
stopped. Points run on a local process pool whose workers are recycled (FMPy issue #110), or on a
Dask cluster (``--scheduler tcp://HOST:PORT``).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from cosim.errors import UserError

#: axis -> the run set-up's LawRequest field (the law's axes) or RunConfig field (speed)
LAW_AXES = {"gamma": "gamma", "force_limit": "force_limit_n", "sample_rate": "sample_rate_hz",
            "delay_samples": "delay_samples"}
RUN_AXES = {**LAW_AXES, "speed_offset_rpm": "speed_offset_rpm"}
INT_AXES = {"delay_samples"}


SWEEP_KEYS = ("method", "samples", "seed", "duration", "controller", "target_amplitude", "scenario", "set")
TABLES = ("sweep", "axes")


class SweepError(UserError, ValueError):
    """A sweep file is malformed or names an unknown key or axis."""


@dataclass(frozen=True)
class SweepSpec:
    axes: dict[str, list[float]]
    method: str = "grid"
    samples: int = 16
    seed: int = 0
    duration_s: float = 4.0
    controller: str = "inprocess"
    target_amplitude: float = 0.05
    scenario: str | None = None
    overrides: tuple[str, ...] = ()

    def points(self) -> list[dict]:
        names = list(self.axes)
        if self.method == "grid":
            combos = itertools.product(*(self.axes[n] for n in names))
            pts = [dict(zip(names, c, strict=True)) for c in combos]
        else:
            from scipy.stats import qmc

            u = qmc.LatinHypercube(d=len(names), seed=self.seed).random(self.samples)
            pts = []
            for row in u:
                p = {}
                for n, x in zip(names, row, strict=True):
                    lo, hi = self.axes[n]
                    p[n] = lo + x * (hi - lo)
                pts.append(p)
        for p in pts:
            for n in INT_AXES & set(p):
                p[n] = int(round(p[n]))
        return pts


def load_sweep(path: str | Path) -> SweepSpec:
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SweepError(f"sweep file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"sweep file {str(path)!r} is not valid TOML: {exc}") from None
    unknown = sorted(set(data) - set(TABLES))
    if unknown:
        raise SweepError(f"sweep file: unknown table(s) {', '.join(unknown)}; the tables are [sweep] and [axes]")
    sw = data.get("sweep", {})
    unknown = sorted(set(sw) - set(SWEEP_KEYS))
    if unknown:
        raise SweepError(f"[sweep]: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(SWEEP_KEYS)}")
    axes = data.get("axes")
    if not isinstance(axes, dict) or not axes:
        raise SweepError("the sweep file needs an [axes] table with at least one axis")
    axes = _flatten_axes(axes)  # bearing.length = [...] (a dotted TOML key) is a nested table
    from plant.scenario import ScenarioError, apply_overrides, load_scenario

    for name, vals in axes.items():
        if not isinstance(vals, list) or not vals or not all(isinstance(v, int | float) for v in vals):
            raise SweepError(f"axis {name!r} must be a non-empty list of numbers")
        if name not in RUN_AXES:
            try:
                apply_overrides(load_scenario(), [f"{name}={vals[0]!r}"])
            except ScenarioError as exc:
                raise SweepError(f"axis {name!r}: {exc}") from None
    method = sw.get("method", "grid")
    if method not in ("grid", "lhs"):
        raise SweepError(f"sweep.method = {method!r} must be 'grid' or 'lhs'")
    if method == "lhs" and any(len(v) != 2 or v[0] > v[1] for v in axes.values()):
        raise SweepError("with method = 'lhs' every axis is [low, high]")
    controller = sw.get("controller", "inprocess")
    if controller not in ("inprocess", "process"):
        raise SweepError(f"sweep.controller = {controller!r} must be 'inprocess' or 'process'")
    spec = SweepSpec(axes={k: [float(x) for x in v] for k, v in axes.items()}, method=method,
                     samples=int(sw.get("samples", 16)), seed=int(sw.get("seed", 0)),
                     duration_s=float(sw.get("duration", 4.0)), controller=controller,
                     target_amplitude=float(sw.get("target_amplitude", 0.05)), scenario=sw.get("scenario"),
                     overrides=tuple(sw.get("set", [])))
    if not 1 <= spec.samples <= 100000:
        raise SweepError(f"sweep.samples = {spec.samples} must be in [1, 100000]")
    if not 0 < spec.duration_s <= 600:
        raise SweepError(f"sweep.duration = {spec.duration_s} must be in (0, 600] s")
    return spec


def _flatten_axes(axes: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in axes.items():
        if isinstance(v, dict):
            out.update(_flatten_axes(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def point_key(spec: SweepSpec, point: dict) -> str:
    blob = json.dumps({"point": point, "duration": spec.duration_s, "controller": spec.controller,
                       "scenario": spec.scenario, "set": spec.overrides, "version": 4}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _scenario_overrides(spec: SweepSpec, point: dict) -> tuple[str, ...]:
    """The scenario overrides of a point: the sweep's own, then the point's scenario axes."""
    return tuple(list(spec.overrides) + [f"{k}={v!r}" for k, v in point.items() if k not in RUN_AXES])


def run_point(spec: SweepSpec, point: dict, out_dir: str, omega_w_rad_s: float | None = None) -> dict:
    """One sweep point (runs in a worker): a lock-step co-simulation plus the CMR prediction.

    ``omega_w_rad_s``: the point's instability speed, computed once per scenario by the parent.
    """
    from cosim.run.executor import run_cosim
    from cosim.run.setup import LawRequest, RunConfig, law_for_scenario
    from plant.scenario import resolve_scenario

    row: dict = {**point}
    try:
        scenario = resolve_scenario(spec.scenario, list(_scenario_overrides(spec, point)))
        law = law_for_scenario(scenario, LawRequest.of(**{LAW_AXES[k]: v for k, v in point.items() if k in LAW_AXES}))
        kw = {RUN_AXES[k]: v for k, v in point.items() if k in RUN_AXES and k not in LAW_AXES}
        cfg = RunConfig(name="sweep", duration_s=spec.duration_s, law=law, plots=False,
                        log_dir=Path(out_dir) / "logs", **kw)
        if spec.controller == "inprocess":
            from cosim.run.executor import run_inprocess

            s, _ = run_inprocess(scenario, cfg, fmu_cache=str(Path(out_dir) / ".fmu-cache"),
                                 omega_w_rad_s=omega_w_rad_s)
        else:
            s = run_cosim(scenario, cfg, omega_w_rad_s=omega_w_rad_s)
    except Exception as exc:  # noqa: BLE001 - a failed point is a row with its reason, not a dead sweep
        return {**row, "outcome": "error", "error": f"{type(exc).__name__}: {exc}"}
    row.update(
        amplitude_rms_bearing1=s["amplitude_rms_bearing1"], frequency_hz=s["frequency_hz"],
        growth_rate_per_s=s["growth_rate_per_s"], eccentricity_max_bearing1=s["eccentricity_max_bearing1"],
        outcome=s["outcome_kind"], outcome_detail=s["outcome"], control_force_peak_n=s["control_force_peak_n"],
        control_force_rms_n=s["control_force_rms_n"], saturation_duty=s["saturation_duty"],
        deadline_misses=s["timing"]["deadline_misses"], cmr_stable=s["reference_stable"],
        cmr_amplitude_rms_bearing1=s["reference_amplitude_rms_bearing1"], wall_s=s["timing"]["wall_s"],
        reference_source=s["reference_source"], reference_statement=s["reference_statement"],
        settles_at_rms_bearing1=s["settles_at_rms_bearing1"], run_longer_than_s=s["run_longer_than_s"],
        amplitude_first_period_rms_bearing1=s["amplitude_first_period_rms_bearing1"],
        amplitude_last_period_rms_bearing1=s["amplitude_last_period_rms_bearing1"],
    )
    return row


@dataclass
class SweepResult:
    rows: list[dict]
    table_csv: Path
    table_parquet: Path | None
    out_dir: Path = Path(".")
    plots: list[str] = field(default_factory=list)  # filled by the command that draws them (cosim.cli.sweep)
    recommendation: dict = field(default_factory=dict)
    cached: int = 0
    scenario: object = None  # the swept scenario (plant.scenario.Scenario), for the figures' case line


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              progress=None) -> SweepResult:
    """Run (or resume) every point; write the table and the recommendation (the figures: cosim.cli.sweep)."""
    out = Path(out_dir)
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    from cosim.run.loop import SlotMap
    from plant.scenario import resolve_scenario

    try:
        scenario = resolve_scenario(spec.scenario, spec.overrides)
        SlotMap(len(scenario.layout.bearings), tuple(a.bearing for a in scenario.layout.actuators))
    except ValueError as exc:
        raise SweepError(f"sweep scenario: {exc}") from None
    points = spec.points()
    from cosim.run.setup import LawRequest, law_for_scenario

    for p in points:  # every point's law is checked before any work (a bad value is one line, not a failed row)
        try:
            law_for_scenario(scenario, LawRequest.of(**{LAW_AXES[k]: v for k, v in p.items() if k in LAW_AXES}))
        except ValueError as exc:
            raise SweepError(f"sweep point {p}: {exc}") from None
    todo, rows_by_key = [], {}
    for p in points:
        k = point_key(spec, p)
        f = cache / f"{k}.json"
        if f.exists():
            rows_by_key[k] = json.loads(f.read_text())
        else:
            todo.append((k, p))
    cached = len(rows_by_key)
    report = progress or _Progress(len(points), cached)
    if todo:
        omega_w = _prebuild_fmus(spec, [p for _, p in todo], out)
        for k, row in _execute(spec, todo, str(out), workers, scheduler, omega_w):
            (cache / f"{k}.json").write_text(json.dumps(row, default=float))
            rows_by_key[k] = row
            report.advance()
    report.done()
    rows = [rows_by_key[point_key(spec, p)] for p in points]
    csv_path, pq_path = write_table(rows, out)
    res = SweepResult(rows, csv_path, pq_path, out, cached=cached, scenario=scenario)
    res.recommendation = recommend(rows, spec.target_amplitude)
    (out / "recommendation.json").write_text(json.dumps(res.recommendation, indent=2, default=float))
    return res


def _prebuild_fmus(spec: SweepSpec, points: list[dict], out: Path) -> dict[tuple[str, ...], float]:
    """Build each distinct FMU once, before the workers start (they would race to build it).

    Returns the instability speed of each distinct scenario (keyed by its overrides), for the points.
    """
    from cosim.run.plan import fmu_for
    from plant.linear import instability_speed
    from plant.model import build_model
    from plant.operating_point import OperatingPoint, rpm_to_rad_s
    from plant.scenario import resolve_scenario

    seen = set()
    omega_w: dict[tuple[str, ...], float] = {}
    for p in points:
        sc_over = _scenario_overrides(spec, p)
        off = p.get("speed_offset_rpm", 5.0)
        if (sc_over, off) in seen:
            continue
        seen.add((sc_over, off))
        sc = resolve_scenario(spec.scenario, list(sc_over))
        model = build_model(sc)
        if sc_over not in omega_w:
            omega_w[sc_over] = instability_speed(model).speed_rad_s
        op = OperatingPoint.at(model, speed_offset_rad_s=rpm_to_rad_s(off), omega_w_rad_s=omega_w[sc_over])
        fmu_for(sc, op, out / ".fmu-cache")
    return omega_w


def _execute(spec, todo, out, workers, scheduler, omega_w):
    if scheduler:
        from distributed import Client, as_completed

        client = Client(scheduler)
        try:
            futures = {client.submit(run_point, spec, p, out, omega_w[_scenario_overrides(spec, p)], pure=False): k
                       for k, p in todo}
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            client.close()
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed

    n = workers or max(1, (os.cpu_count() or 2))
    if n == 1:
        for k, p in todo:
            yield k, run_point(spec, p, out, omega_w[_scenario_overrides(spec, p)])
        return
    # max_tasks_per_child recycles workers: FMPy leaks after ~1000 instances in one process (FMPy #110)
    with ProcessPoolExecutor(max_workers=n, max_tasks_per_child=25) as pool:
        futs = {pool.submit(run_point, spec, p, out, omega_w[_scenario_overrides(spec, p)]): k for k, p in todo}
        for f in as_completed(futs):
            yield futs[f], f.result()


class Quiet:
    """No progress output (--json, CI, or stderr not a terminal)."""

    def advance(self) -> None:
        pass

    def done(self) -> None:
        pass


class _Progress:
    def __init__(self, total: int, already: int):
        self.total, self.n = total, already
        self._draw()

    def _draw(self) -> None:
        width = 30
        fill = int(width * self.n / max(self.total, 1))
        sys.stderr.write(f"\rsweep [{'#' * fill}{'.' * (width - fill)}] {self.n}/{self.total}")
        sys.stderr.flush()

    def advance(self) -> None:
        self.n += 1
        self._draw()

    def done(self) -> None:
        sys.stderr.write("\n")


COLUMNS = ["gamma", "force_limit", "sample_rate", "delay_samples", "speed_offset_rpm", "amplitude_rms_bearing1",
           "frequency_hz", "growth_rate_per_s", "eccentricity_max_bearing1", "outcome", "outcome_detail",
           "settles_at_rms_bearing1", "reference_source", "control_force_peak_n",
           "control_force_rms_n", "saturation_duty", "deadline_misses", "cmr_amplitude_rms_bearing1", "cmr_stable",
           "wall_s", "error"]


def write_table(rows: list[dict], out: Path) -> tuple[Path, Path | None]:
    import csv

    extra = sorted({k for r in rows for k in r} - set(COLUMNS))
    cols = [c for c in COLUMNS if any(c in r for r in rows)] + extra
    csv_path = out / "sweep.csv"
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({c: r.get(c, "") for c in cols})
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return csv_path, None
    pq_path = out / "sweep.parquet"
    pq.write_table(pa.table({c: [r.get(c) for r in rows] for c in cols}), pq_path)
    return csv_path, pq_path


DECIDED = ("whirl", "decay", "whip", "contact")  # verdicts a recommendation may rest on


def settled_amplitude(row: dict) -> float | None:
    """The RMS a whirl row settles at (the reference's for one still approaching it), else its measured RMS."""
    a = row.get("settles_at_rms_bearing1")
    return row.get("amplitude_rms_bearing1") if a is None else a


def recommend(rows: list[dict], target: float) -> dict:
    """The smallest force limit, and the gamma range, that keep whirl below ``target`` at every swept speed.

    Done separately for the points without sampling delay and with it (delay_samples > 0). Only decided verdicts
    count (:data:`DECIDED`): an undetermined point is neither a success nor a failure -- it is listed under
    ``undetermined`` with the duration that would tell -- and a setting qualifies when every decided point of it
    whirls (or decays) below the target and each speed has one. ``whirl`` lists, per force limit, the gammas
    whose decided points all whirl or decay, whatever their amplitude.
    """
    out: dict = {"target_amplitude_rms_bearing1": target}
    for label, pick in (("without_delay", lambda r: r.get("delay_samples", 0) == 0),
                        ("with_delay", lambda r: r.get("delay_samples", 0) > 0)):
        rs = [r for r in rows if pick(r) and r.get("outcome") != "error"]
        out[label] = _recommend_group(rs, target) if rs else None
    return out


def _recommend_group(rs: list[dict], target: float) -> dict:
    """:func:`recommend` for one group of rows (without or with delay)."""
    speeds = sorted({r.get("speed_offset_rpm", 0.0) for r in rs})
    decided = [r for r in rs if r.get("outcome") in DECIDED]

    def good(r: dict) -> bool:
        a = settled_amplitude(r)
        return r["outcome"] in ("whirl", "decay") and a is not None and a <= target

    def setting(f: float, g: float) -> list[dict]:
        return [r for r in decided if r.get("force_limit", 1.0) == f and r.get("gamma") == g]

    best = None
    whirl = []
    for f in sorted({r.get("force_limit", 1.0) for r in rs}):
        gammas = sorted({r.get("gamma") for r in rs if r.get("force_limit", 1.0) == f})
        held = [g for g in gammas if setting(f, g) and all(r["outcome"] in ("whirl", "decay") for r in setting(f, g))]
        if held:
            whirl.append({"force_limit_n": f, "gammas": held})
        ok = [g for g in gammas if setting(f, g) and all(good(r) for r in setting(f, g))]
        if best is None and ok and all(any(good(r) for g in ok for r in setting(f, g)
                                           if r.get("speed_offset_rpm", 0.0) == s) for s in speeds):
            best = {"force_limit_n": f, "gamma_range": [min(ok), max(ok)], "speeds_rpm": speeds,
                    "peak_force_n": max(r["control_force_peak_n"] for g in ok for r in setting(f, g))}
    entry = best or {"force_limit_n": None, "note": "no swept setting keeps every speed in whirl below the target"}
    entry["whirl"] = whirl
    entry["undetermined"] = [{k: r.get(k) for k in ("gamma", "force_limit", "delay_samples", "speed_offset_rpm",
                                                    "outcome_detail", "run_longer_than_s")}
                             for r in rs if r.get("outcome") not in DECIDED]
    return entry
