"""The cubic law with saturation and sample delay, against hand-computed sequences."""

from __future__ import annotations

import pytest

from controller.law import (
    DELAY_MAX,
    FORCE_LIMIT_MAX,
    LAW_OPTIONS,
    ControlLaw,
    CubicLaw,
    LawError,
    SlotLaw,
    law_argv,
    law_from_options,
    parse_option,
)

U = [1e-5, 2e-5, 5e-5, 1e-4, -1e-4, 0.0]
# gamma * u^3 with gamma = -8e13 N/m^3, clipped to +-50 N (hand-computed):
F = [-0.08, -0.64, -10.0, -50.0, 50.0, 0.0]
SAT = [False, False, False, True, True, False]


def run(law: CubicLaw, us: list[float]) -> list:
    return [law.step(u, -u) for u in us]


def test_law_without_delay_hand_computed() -> None:
    """Oracle: hand calculation of sat(-8e13 * u^3, +-50 N); bearing 2 sees -u."""
    out = run(CubicLaw(ControlLaw.uniform(-8e13, 50.0, 0, 1000.0)), U)
    assert [o.force[0] for o in out] == pytest.approx(F, rel=1e-12, abs=1e-15)
    assert [o.force[1] for o in out] == pytest.approx([-f for f in F], rel=1e-12, abs=1e-15)
    assert [o.saturated for o in out] == [(s, s) for s in SAT]


def test_law_with_two_sample_delay_hand_computed() -> None:
    """Oracle: N = 2 — command at sample k comes from sample k - 2, zero before."""
    out = run(CubicLaw(ControlLaw.uniform(-8e13, 50.0, 2, 1000.0)), U)
    assert [o.force[0] for o in out] == pytest.approx([0.0, 0.0, *F[:4]], rel=1e-12, abs=1e-15)
    assert [o.saturated[0] for o in out] == [False, False, *SAT[:4]]


def test_law_is_bit_reproducible_and_reset_empties_the_delay_line() -> None:
    """Oracle: determinism — same inputs give identical floats; reset restarts from zeros."""
    law = CubicLaw(ControlLaw.uniform(-3.3e13, 20.0, 3, 1000.0))
    first = run(law, U)
    law.reset()
    assert run(law, U) == first
    assert run(CubicLaw(ControlLaw.uniform(-3.3e13, 20.0, 3, 1000.0)), U) == first


def test_zero_gamma_gives_zero_force() -> None:
    """Oracle: f = 0 * u^3 = 0 (the uncontrolled baseline)."""
    assert all(o.force == (0.0, 0.0) for o in run(CubicLaw(ControlLaw.uniform(0.0, 1.0, 0, 1000.0)), U))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"gamma": 1e12, "force_limit_n": 50.0}, "gamma must be"),
     ({"gamma": float("nan"), "force_limit_n": 50.0}, "gamma must be"),
     ({"gamma": -1e12, "force_limit_n": 0.0}, "force_limit must be in"),
     ({"gamma": -1e12, "force_limit_n": 200.0}, "force_limit must be in"),
     ({"gamma": -1e12, "force_limit_n": 5.0, "delay_samples": -1}, "delay_samples"),
     ({"gamma": -1e12, "force_limit_n": 5.0, "delay_samples": 1.5}, "delay_samples"),
     ({"gamma": -1e12, "force_limit_n": 5.0, "delay_samples": DELAY_MAX + 1}, "delay_samples")],
)
def test_invalid_parameters_name_the_range(kwargs: dict, match: str) -> None:
    """Oracle: parameter ranges — gamma in [-1e16, 0], F_max in (0, 134.217727] N, N in [0, 1000]."""
    with pytest.raises(LawError, match=match):
        ControlLaw((SlotLaw(**kwargs), SlotLaw(-1.0)), 1000.0)
    with pytest.raises(LawError, match=match.replace("gamma", "gamma2").replace("limit", "limit2")
                       .replace("delay_samples", "delay_samples2")):
        ControlLaw((SlotLaw(-1.0), SlotLaw(**kwargs)), 1000.0)


def test_the_limits_are_the_frames_and_the_options_use_them() -> None:
    """Oracle: the DBC's ActuatorCommand force range (28-bit signed, 1e-6 N: 134.217727 N) and the law's own
    limits, the same through the command line's parser."""
    from buscontract.spec import COMMAND, Contract

    sig = Contract.load().frames[COMMAND].message.get_signal_by_name("ForceActuator1")
    assert pytest.approx(sig.maximum) == FORCE_LIMIT_MAX
    limit = next(o for o in LAW_OPTIONS if o.flag == "--force-limit")
    assert parse_option(limit, repr(FORCE_LIMIT_MAX)) == FORCE_LIMIT_MAX
    with pytest.raises(LawError, match="--force-limit must be in"):
        parse_option(limit, "134.3")
    with pytest.raises(LawError, match="sample_rate must be in"):
        ControlLaw.uniform(-1.0, 1.0, 0, 5.0)


def test_the_option_table_round_trips_a_law() -> None:
    """Oracle: identity -- the arguments written for a law parse back to the same law, slot 2 included."""
    for law in (ControlLaw.uniform(-8e13, 1.0, 0, 5000.0),
                ControlLaw((SlotLaw(-8e13, 1.0, 0), SlotLaw(-2e13, 0.5, 3)), 1234.5),
                ControlLaw((SlotLaw(0.0, 134.217727, 1000), SlotLaw(0.0, 134.217727, 0)), 20000.0)):
        argv = law_argv(law)
        values = {}
        for flag, raw in zip(argv[::2], argv[1::2], strict=True):
            opt = next(o for o in LAW_OPTIONS if o.flag == flag)
            values[opt.dest] = parse_option(opt, raw)
        assert law_from_options(values) == law
        assert ControlLaw.from_dict(law.to_dict()) == law
    assert "--gamma2" not in law_argv(ControlLaw.uniform(-1.0))  # slot 2 as slot 1: not written


def test_controller_options_round_trip_through_the_controller_parser() -> None:
    """Oracle: identity through the controller's own argparse -- the master's launch arguments are what the
    controller parses, and every table entry is a ControllerOptions field."""
    import argparse
    from dataclasses import fields

    from controller.cli import build_parser
    from controller.options import OPTIONS, ControllerOptions, from_namespace

    assert {o.dest for o in OPTIONS} | {"law"} == {f.name for f in fields(ControllerOptions)}
    opts = ControllerOptions(ControlLaw((SlotLaw(-8e13, 1.0, 2), SlotLaw(-1e13, 0.25, 0)), 5000.0),
                             mode="realtime", watchdog_timeout=0.5, session=77, heartbeat_timeout=60.0,
                             parent_pid=4242, bus_interface="rotorbus", bus_channel="x", cpu=1)
    parsed = build_parser(argparse.ArgumentParser()).parse_args(opts.argv())
    assert from_namespace(parsed) == opts
