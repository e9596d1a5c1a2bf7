"""A run's digest: bounded memory, and the summary of the whole record.

Oracles: the whole-record computation (cosim.run.summary.motion_summary on every sample, the definition the
digest replaces) for the figures, to the last bit where the arithmetic is the same; exact counting for the
envelope and the histograms; a process's peak RSS for the flat memory of real runs.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cosim.run.digest import BLOCK, HIST_EDGES_S, RunDigest
from cosim.run.summary import bearing_summaries, digest_bearings, digest_summary, motion_summary

C = 90e-6


def _run(seconds: float, rate: float = 5000.0, growth: float = 0.04, seed: int = 3):
    """A synthetic growing whirl at two bearings with measurement noise: t, relative (2, 2, n), force (2, n)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate)) / rate
    amp = 0.03 * C * np.exp(growth * t)
    ph = 2 * np.pi * 20.87 * t
    r1 = np.array([1e-6 + amp * np.cos(ph), -2e-6 + amp * np.sin(ph)]) + rng.normal(0, 1e-9, (2, len(t)))
    r2 = 0.8 * r1
    force = np.array([-8e13 * (r1[0] - 1e-6) ** 3, -8e13 * (r2[0] - 0.8e-6) ** 3])
    return t, np.stack([r1, r2]), force


def _digest(t, rel, force, window=None):
    r_e = np.array([[1e-6, -2e-6], [0.8e-6, -1.6e-6]])
    d = RunDigest(2, r_e, [C, C], **({} if window is None else {"window": window}))
    walls = np.full(len(t), 1.2e-4)
    for k in range(len(t)):
        d.add(t[k], rel[:, :, k], force[:, k], (abs(force[0, k]) > 1e-3, False), False, walls[k], 1e-5, 8e-5, 2e-5)
    return d.finish(), r_e


@pytest.mark.parametrize("window", [None, 3000])
def test_the_digest_gives_the_whole_records_summary(window):
    """Oracle: motion_summary / bearing_summaries on every sample (the former definition). Amplitude,
    frequency, growth rate, its interval and the outcome agree to the last bit (the same period marks, continued
    block by block); the force RMS to rounding (sums in another order); also with a ring shorter than the run."""
    t, rel, force = _run(6.0)
    d, r_e = _digest(t, rel, force, window)
    assert d.n == len(t) > 5 * BLOCK
    ref = {"amplitude_rms_bearing1": 0.05, "frequency_hz": 20.9, "stable": True}
    whole = motion_summary(t, rel[0], r_e[0], C, force=force, reference=ref)
    streamed = digest_summary(d, reference=ref)
    rms = streamed.pop("control_force_rms_n")
    assert rms == pytest.approx(whole.pop("control_force_rms_n"), rel=1e-13)
    assert streamed == whole
    assert digest_bearings(d) == bearing_summaries(t, rel, r_e, [C, C])
    assert d.saturation_duty == np.mean(np.array([np.abs(force[0]) > 1e-3, np.zeros(len(t), bool)]))


def test_memory_does_not_grow_with_the_duration():
    """Oracle: the digest's own accounting -- 10x the samples cost at most the two numbers per whirl period
    more (the period marks); the envelope stays at its cap and merges exactly (min of mins, max of maxes)."""
    t, rel, force = _run(2.0, growth=0.0)
    short, _ = _digest(t, rel, force)
    t, rel, force = _run(20.0, growth=0.0)
    long, _ = _digest(t, rel, force)
    periods = 20.87 * (20.0 - 2.0)
    marks = 2 * 8 * 2 * periods * 1.2  # two bearings, two floats per period
    envelope_cap = 4096 * (2 + 2 * 3) * 8  # bins x (start, end, min and max of 3 channels)
    assert long.memory_bytes() - short.memory_bytes() < marks + envelope_cap
    t0, t1, lo, hi = long.envelope.bands()
    assert len(t0) <= 4096
    eps = np.hypot(*rel[0]) / C
    assert lo[:, 0].min() == eps.min() and hi[:, 0].max() == eps.max()
    assert hi[:, 1].max() == force[0].max() and lo[:, 2].min() == force[1].min()


def test_wall_time_quantiles_are_within_one_bin():
    """Oracle: numpy's exact quantiles of the same times; the histogram's bins are 2.3 % wide."""
    rng = np.random.default_rng(0)
    x = np.exp(rng.normal(np.log(1.3e-4), 0.4, 50_000))
    d = RunDigest(1, np.zeros((1, 2)), [C])
    for k, v in enumerate(x):
        d.add(k * 2e-4, np.zeros((1, 2)), (0.0, 0.0), (False, False), False, v, 0.0, 0.0, 0.0)
    d.finish()
    width = HIST_EDGES_S[1] / HIST_EDGES_S[0]
    for q in (0.5, 0.99):
        assert abs(np.log(d.wall_quantile_us(0, q) / (np.quantile(x, q) * 1e6))) <= np.log(width)
    assert d.wall_max_us(0) == x.max() * 1e6
    assert abs(d.slower_than(2e-4) - np.sum(x > 2e-4)) <= np.sum(np.abs(np.log(x / 2e-4)) < np.log(width))


_RSS = """
import json, resource, sys
from controller.law import ControlLaw
from cosim.run.executor import run_inprocess
from cosim.run.setup import RunConfig
from plant.scenario import resolve_scenario
cfg = RunConfig(name="rss", duration_s=float(sys.argv[1]), plots=False, log_dir=__import__("pathlib").Path(sys.argv[2]),
                law=ControlLaw.uniform(-8e13, 1.0, 0, 5000.0))
s, _ = run_inprocess(resolve_scenario(None, []), cfg)
print(json.dumps({"rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "cycles": s["timing"]["cycles"]}))
"""


def test_a_longer_run_needs_no_more_memory(tmp_path):
    """Oracle: the process's peak RSS (getrusage) of a 1 s and a 12 s run at 5 kHz (12x the samples): within
    20 MB of each other, where a record of every sample would add ~1 MB per simulated second."""
    out = []
    for seconds in (1.0, 12.0):
        p = subprocess.run([sys.executable, "-c", _RSS, str(seconds), str(tmp_path)], capture_output=True, text=True,
                           timeout=600, check=True)
        out.append(json.loads(p.stdout.strip().splitlines()[-1]))
    assert out[1]["cycles"] == 12 * out[0]["cycles"] == 60000
    assert out[1]["rss_kb"] - out[0]["rss_kb"] < 20 * 1024, out
