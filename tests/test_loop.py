"""The run loop as an object and the plant's declarations: what a plant declares (capabilities,
ids, report) is what the loop reads; the MPC is built by a factory the caller may give; the loop
moves the platoons its plant moves (one today)."""

import dataclasses
import functools
from pathlib import Path

import pytest

from perl_sumo.control.mpc import PlatoonMPC
from perl_sumo.errors import ConfigError
from perl_sumo.experiments.loop import RunLoop
from perl_sumo.experiments.runner import run
from perl_sumo.platoon.plant import PlantCapabilities, PlantReport
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.schema import ErrorModel
from perl_sumo.sim.pointmass import PointMassPlant

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cfg():
    return load_config(ROOT / "scenarios.yaml")


def test_the_point_mass_plant_declares_its_honest_defaults(cfg):
    plant = PointMassPlant.from_scenario(cfg.scenario("paper-s2"))
    assert plant.capabilities == PlantCapabilities()  # no traffic, limits, models, native drive
    assert plant.ids == ["leader", "f1", "f2", "f3", "f4"]
    assert (plant.t0_sumo_s, plant.road_offset_m, plant.lanes, plant.timing) == (0.0, 0.0, [], {})
    assert plant.report() == PlantReport(counts={"collisions": 0, "cutins": 0})
    limited = PointMassPlant.from_scenario(cfg.scenario("hard-braking"))
    assert limited.capabilities == PlantCapabilities(vehicle_limits=True)
    with pytest.raises(ConfigError, match=r"profile 'sumo' \(a free leader\) needs the SUMO"):
        PointMassPlant.from_scenario(cfg.scenario("corridor"))


def test_a_collision_is_counted_by_the_plant(cfg):
    push = ErrorModel(c0=20.0, c1=1.0, c2=0.0, noise_std_mps=0.0)  # the followers run ahead
    plant = PointMassPlant.from_scenario(cfg.scenario("paper-s1"))
    result = run(cfg.scenario("paper-s1"), "mpc", push, 0, "push", plant=plant)
    assert result.status == "collision"
    assert plant.report().counts == {"collisions": 1, "cutins": 0}


def test_the_loop_reads_the_declared_capabilities(cfg):
    s2 = cfg.scenario("paper-s2")
    built = []

    def spy(*args, **kwargs):
        built.append(kwargs["cutin_rows"])
        return PlatoonMPC(*args, **kwargs)

    plant = PointMassPlant.from_scenario(s2)
    plant.capabilities = PlantCapabilities(traffic=True)  # as a plant with traffic declares
    assert run(s2, "mpc", cfg.error("none"), plant=plant, mpc_factory=spy).status == "ok"
    assert built == [True]  # declared traffic: the MPC has its cut-in rows
    plant.capabilities = PlantCapabilities()
    with pytest.raises(ConfigError, match=r"sumo:idm.*needs the SUMO plant"):
        run(s2, "sumo:idm", cfg.error("none"), plant=plant)
    limited = cfg.scenario("hard-braking")
    plant = PointMassPlant.from_scenario(limited)
    plant.capabilities = PlantCapabilities()  # its limits on, but declared off
    with pytest.raises(ConfigError, match=r"hard-braking\.vehicle_limits: this plant"):
        run(limited, "mpc", cfg.error("none"), plant=plant)


def test_an_mpc_factory_records_the_runs_qps_and_changes_nothing(cfg):
    s2 = dataclasses.replace(cfg.scenario("paper-s2"), duration_s=3.0)
    records: list = []
    recorded = run(
        s2,
        "mpc+q",
        cfg.error("affine"),
        1,
        mpc_factory=functools.partial(PlatoonMPC, record=records),
    )
    plain = run(s2, "mpc+q", cfg.error("affine"), 1)
    assert len(records) == s2.steps
    timings = ["solve_time_s", "qp_time_s"]
    assert recorded.steps.drop(columns=timings).equals(plain.steps.drop(columns=timings))


def test_the_loop_moves_the_platoons_its_plant_moves(cfg):
    s2 = cfg.scenario("paper-s2")
    plant = PointMassPlant.from_scenario(s2)
    with pytest.raises(ValueError, match="one platoon"):
        RunLoop(plant, [], s2.steps, s2.dt_s, 40.0)


class Runaway(PointMassPlant):
    """The point-mass plant whose followers jump to 500 m/s more at t = 0.5 s."""

    def step(self, u_actuated):
        state = super().step(u_actuated)
        return dataclasses.replace(state, v=state.v + 500.0) if state.time_s > 0.45 else state


def test_a_diverged_run_ends_at_the_step_it_diverged_unlogged(cfg):
    s2 = cfg.scenario("paper-s2")
    result = run(s2, "mpc", cfg.error("none"), plant=Runaway.from_scenario(s2))
    assert result.status == "diverged"
    assert (
        result.message
        == "aborted: the platoon diverged: follower 1 at 515 m/s (> 3 x v_max) at t=0.5 s"
    )
    steps = result.steps
    assert steps["time_s"].max() == pytest.approx(0.5)  # t_0 .. t_5: 6 rows a vehicle
    assert len(steps) == 6 * 5 and result.timing["steps"] == 5
    assert steps[steps["time_s"] > 0.45]["p_m"].isna().all()  # its state is not logged
    assert steps[steps["time_s"] < 0.45]["p_m"].notna().all()
