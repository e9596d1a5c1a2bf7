"""A run's summary: motion figures, reference, actuators, timing and the real-time verdict, as a dict (the JSON)."""

from __future__ import annotations

from pathlib import Path

from cosim.run.loop import RunRecord
from cosim.run.plan import RunPlan
from cosim.run.setup import RunConfig
from cosim.run.summary import digest_bearings, digest_summary
from plant.operating_point import rad_s_to_rpm

#: in real time, more deadline misses than this fraction of cycles make the result not meaningful: the plant
#: then saw a jittering delay, not the total delay its reference was computed for
REALTIME_MISS_LIMIT = 0.01


def realtime_verdict(mode: str, misses: int, cycles: int, rate_hz: float, budget: int) -> tuple[bool, str | None]:
    """(result meaningful, the warning) for a real-time run's deadline misses (lock-step: (True, None))."""
    if mode != "realtime" or not cycles or misses == 0:
        return True, None
    share = misses / cycles
    text = (f"{misses} of {cycles} real-time deadlines missed ({100 * share:.2g} %): at those samples the command "
            f"answering sample k - {budget} had not arrived and the previous force was held, so the plant saw "
            "more delay than the total its reference assumes")
    if share > REALTIME_MISS_LIMIT:
        return False, (f"{text}; this result is not meaningful (raise --latency-budget, lower the rate, or use "
                       "--mode lockstep)")
    return True, text


def latency_line(mode: str, latency: dict) -> str | None:
    """The one line that says the realized latency differs from the declared budget (None when it matches)."""
    if not latency["commands"]:
        return None
    budget, worst, typical = latency["budget_samples"], latency["max_samples"], latency["typical_samples"]
    if mode != "realtime":
        if worst:
            return f"lock-step commands answered up to {worst} samples after their measurement"
        return None
    if worst > budget:
        late = sum(v for k, v in latency["counts_by_samples"].items() if int(k) > budget)
        return (f"realized latency up to {worst} samples (typically {typical}) exceeds the budget of {budget}: "
                f"{late} commands came too late")
    if worst < budget:
        return (f"realized latency at most {worst} samples (typically {typical}), below the budget of {budget}: "
                f"every command waited to sample k + {budget}; a budget of {max(worst, 1)} would also have held")
    return None


def summarize(plan: RunPlan, rec: RunRecord, cfg: RunConfig, stats: dict, bus: dict | None,
              log_path: Path | None, setup_s: float) -> dict:
    """The run summary, from the run's digest (the figures of :func:`cosim.run.summary.motion_summary`, which
    replay computes from the log)."""
    op, ref = plan.op, plan.reference
    out: dict = {
        "name": cfg.name,
        "log_path": None if log_path is None else str(log_path),
        "speed_rad_s": op.speed_rad_s,
        "speed_offset_rpm": rad_s_to_rpm(op.speed_offset_rad_s),
        "gamma": cfg.law.slots[0].gamma,
        "mode": cfg.mode,
        "sample_rate_hz": cfg.sample_rate_hz,
        "delay_samples": cfg.law.slots[0].delay_samples,
        "latency_budget_samples": cfg.latency_budget_samples if cfg.mode == "realtime" else 0,
        "total_delay_samples": cfg.total_delay_samples,
        "force_limit_n": cfg.law.slots[0].force_limit_n,
        "simulated_s": rec.digest.t_last if rec.n else 0.0,
        "end_reason": rec.end_reason,
        "end_detail": rec.end_detail,
    }
    m = digest_summary(rec.digest, contact=rec.end_reason == "contact", reference=ref.summary_dict())
    out.update(m)
    model = plan.model
    out["bearings"] = digest_bearings(rec.digest)
    out["actuators"] = [{"slot": s + 1, "bearing": b + 1, "gamma": cfg.law.slots[s].gamma,
                         "force_limit_n": cfg.law.slots[s].force_limit_n,
                         "delay_samples": cfg.law.slots[s].delay_samples}
                        for s, b in enumerate(model.actuator_bearings)]
    rc = ref.cycle
    out["reference_amplitude_rms_bearing1"] = rc.amplitude_rms(0) if rc else None
    out["reference_frequency_hz"] = rc.frequency_hz if rc else None
    out["reference_stable"] = rc.stable if rc else None
    out["reference_model"] = ref.model_description
    out["reference_includes_delay"] = ref.actuator is not None and ref.gamma != 0.0
    out["reference_order"] = ref.order
    out["reference_converged"] = ref.converged
    out["reference_error_rms_estimate"] = ref.error_rms
    out["reference_cpu_s"] = ref.seconds
    out["reference_source"] = ref.source
    out["reference_method"] = ref.method
    out["reference_statement"] = ref.statement
    out["reference_fallback_reason"] = ref.fallback_reason
    out["reference_complete"] = ref.complete
    out["reference_cycles"] = [] if (d := ref.summary_dict()) is None else d["cycles"]
    if m["amplitude_rms_bearing1"] is not None and rc:
        out["amplitude_difference_relative"] = m["amplitude_rms_bearing1"] / rc.amplitude_rms(0) - 1
        out["frequency_difference_hz"] = m["frequency_hz"] - rc.frequency_hz
    if rec.end_reason not in ("completed", "contact"):
        out["outcome"] = f"{rec.end_reason}: {m['outcome']}" if rec.end_reason == "sensor_out_of_range" \
            else rec.end_reason
        out["outcome_kind"] = "undetermined" if rec.end_reason != "sensor_out_of_range" else m["outcome_kind"]
    d = rec.digest
    out["saturation_duty"] = d.saturation_duty
    out["failsafe_samples"] = d.failsafe
    out["timing"] = {
        "cycles": rec.n,
        "wall_s": rec.wall_s,
        "setup_s": setup_s,
        "cycles_per_s": rec.n / rec.wall_s if rec.wall_s > 0 else 0.0,
        "realtime_factor": d.t_last / rec.wall_s if rec.n and rec.wall_s > 0 else 0.0,
        # quantiles from logarithmic histograms (to within 2.3 %), maxima exact
        "cycle_median_us": d.wall_quantile_us(0, 0.5),
        "cycle_p99_us": d.wall_quantile_us(0, 0.99),
        "cycle_max_us": d.wall_max_us(0),
        "fmu_median_us": d.wall_quantile_us(1, 0.5),
        "bus_median_us": d.wall_quantile_us(2, 0.5),
        "log_median_us": d.wall_quantile_us(3, 0.5),
        "deadline_misses": rec.deadline_misses,
        "master_overruns": rec.master_overruns,
        "worst_start_lateness_us": rec.worst_lateness_s * 1e6,
    }
    out["latency"] = rec.latency.summary()
    out["law_check"] = None if rec.law_check is None else rec.law_check.to_dict()
    out["warnings"] = []
    meaningful, verdict = realtime_verdict(cfg.mode, rec.deadline_misses, rec.n, cfg.sample_rate_hz,
                                           cfg.latency_budget_samples)
    out["result_meaningful"] = meaningful
    if verdict is not None:
        out["warnings"].append(verdict)
    if not meaningful:
        out["outcome"] = f"not meaningful ({out['outcome']})"
    if (line := latency_line(cfg.mode, out["latency"])) is not None:
        out["warnings"].append(line)
    if rec.law_check is not None and not rec.law_check.ok:
        out["warnings"] += [f"the controller's commands are not its law: {line}" for line in rec.law_check.lines()
                            if "differ" in line]
    if cfg.mode == "realtime" and rec.master_overruns:
        out["warnings"].append(f"the master itself started {rec.master_overruns} samples more than half a sample "
                               f"late (worst {rec.worst_lateness_s * 1e6:.0f} us): this machine did not keep "
                               f"{cfg.sample_rate_hz:g} Hz")
    if bus is not None:
        out["bus"] = bus
    out["controller"] = stats
    if log_path is not None and Path(log_path).is_file() and out["simulated_s"] > 0:  # the closed log's size
        size = Path(log_path).stat().st_size  # = RunLog.bytes_written
        out["log_bytes"], out["log_bytes_per_simulated_s"] = size, size / out["simulated_s"]
    return out
